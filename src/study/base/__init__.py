"""The leaves every layer may use: typed configs and their one-line errors, files, paths, machine timings."""
