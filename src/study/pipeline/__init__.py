"""The pipeline: params files and sweeps, planning the tasks of a sweep, and executing them."""
