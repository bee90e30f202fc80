# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Supervised make_classification (paper Fig. 10 and 11)
#
# Skolik re-uploading and full-encoding UQC models on n qubits (L = 5) trained on `make_classification` with n features, n = 2, 4, ..., 12: MSE against the one-hot label, batch 32, AMSGrad with the learning rates of the RL study. Settings: `params/supervised.yaml` (docs/study.md#s8); the data, split, feature scaling and output choices the paper leaves open are listed in `src/study/trainers/supervised.py` and docs/study.md#s8.

# %% tags=["parameters"]
# Parameters (papermill sets these): the profile, what to change in it, and where and how it runs.
profile = "quick"  # "quick" (about 1 min here), "paper" (the paper's settings: 22 min, announced first) or "smoke" (seconds)
overrides = {}  # what the runs compute: the knobs models (independently initialised models per family and n), epochs (training epochs), seed, and any config key, dotted; a dict or the text SET takes, e.g. {"epochs": 20, "batch_size": 16}
options = {}  # where and how it runs, not what: device ("cpu", "cuda" or "auto"), scheduler, workers, results_dir, figures_dir, reference, stored_only; help(notebook.RunOptions) says each

# %% [markdown]
# The cell below shows the circuit, each figure with what the paper shows and what to look for, and the paper's
# claims checked on this run; `nb.panels("<panel>")` in a new cell draws one panel again.

# %%
from study import notebook

nb = notebook.show("supervised", profile, overrides, options)
