"""The numerics: the state-vector simulator, the circuit families, the models, gradients, the optimiser and
the environments. It knows nothing of runs, stores or studies."""
