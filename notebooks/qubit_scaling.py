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
# # Qubit scaling of the full-encoding UQC (paper Fig. 9)
#
# Full-encoding UQC with n = 2, 4, ..., 12 qubits; CartPole-v0 measures two half products, Acrobot-v1 three groups as in the authors' code. Settings: `params/qubit_scaling.yaml` (docs/study.md#s7). Following the authors' code, time-limit truncation counts as a terminal transition and the recorded gradient norm covers every parameter group, trainable or not (docs/study.md#s4).

# %% tags=["parameters"]
# Parameters (papermill sets these): the profile, what to change in it, and where and how it runs.
profile = "quick"  # "quick" (about 13 min here), "paper" (the paper's settings: hours, most of them the 12-qubit runs, announced first) or "smoke" (seconds)
overrides = {}  # what the runs compute: the knobs agents (per configuration), episodes (per agent, every environment; paper: 500 on both), seed, and any config key, dotted; a dict or the text SET takes, e.g. {"lr.variational": 0.01, "dqn.batch_size": 32}
options = {}  # where and how it runs, not what: device ("cpu", "cuda" or "auto"), scheduler, workers, results_dir, figures_dir, reference, stored_only; help(notebook.RunOptions) says each

# %% [markdown]
# The cell below shows the circuit, each figure with what the paper shows and what to look for, and the paper's
# claims checked on this run; `nb.panels("<panel>")` in a new cell draws one panel again.

# %%
from study import notebook

nb = notebook.show("qubit_scaling", profile, overrides, options)
