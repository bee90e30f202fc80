"""Records: a run's kind and identity, the results store, digests, checkpoints, the result type, metric
aggregates, the device choice and the checks made before compute."""
