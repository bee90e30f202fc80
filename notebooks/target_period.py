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
# # Target-network period C (paper Fig. 5 and 6)
#
# The Skolik re-uploading model with both scalings trainable, for four target periods C per environment (CartPole-v0: 1, 500, 1000, 2500; Acrobot-v1: 100, 1000, 2500, 5000; 300 episodes). Settings: `params/target_period.yaml` (docs/study.md#s7). Following the authors' code, time-limit truncation counts as a terminal transition and the recorded gradient norm covers every parameter group, trainable or not (docs/study.md#s4).

# %% tags=["parameters"]
# Parameters (papermill sets these): the profile, what to change in it, and where and how it runs.
profile = "quick"  # "quick" (about 1.5 min here), "paper" (the paper's settings: 16 min, announced first) or "smoke" (seconds)
overrides = {}  # what the runs compute: the knobs agents (per configuration), episodes (per agent, every environment; paper: 300 on both), seed, and any config key, dotted; a dict or the text SET takes, e.g. {"agents": 3, "lr.variational": 0.01}; naming the C axis replaces it: {"dqn.target_every": [50, 100]}
options = {}  # where and how it runs, not what: device ("cpu", "cuda" or "auto"), scheduler, workers, results_dir, figures_dir, reference, stored_only; help(notebook.RunOptions) says each

# %% [markdown]
# The cell below shows the circuit, each figure with what the paper shows and what to look for, and the paper's
# claims checked on this run; `nb.panels("<panel>")` in a new cell draws one panel again.

# %%
from study import notebook

nb = notebook.show("target_period", profile, overrides, options)
