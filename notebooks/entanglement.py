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
# # Entanglement in the UQC (paper Fig. 7)
#
# The universal quantum classifier with one qubit, and with 2 and 4 qubits in full and partial encoding, each with and without the CZ ring between layers (L = 5). Settings: `params/entanglement.yaml` (docs/study.md#s7). Following the authors' code, time-limit truncation counts as a terminal transition and the recorded gradient norm covers every parameter group, trainable or not (docs/study.md#s4).

# %% tags=["parameters"]
# Parameters (papermill sets these): the profile, what to change in it, and where and how it runs.
profile = "quick"  # "quick" (about 5 min here), "paper" (the paper's settings: 53 min, announced first) or "smoke" (seconds)
overrides = {}  # what the runs compute: the knobs agents (per configuration), episodes (per agent, every environment; paper: CartPole 1000, Acrobot 500), seed, and any config key, dotted; a dict or the text SET takes, e.g. {"agents": 5, "model.n_layers": 3}
options = {}  # where and how it runs, not what: device ("cpu", "cuda" or "auto"), scheduler, workers, results_dir, figures_dir, reference, stored_only; help(notebook.RunOptions) says each

# %% [markdown]
# The cell below shows the circuit, each figure with what the paper shows and what to look for, and the paper's
# claims checked on this run; `nb.panels("<panel>")` in a new cell draws one panel again.

# %%
from study import notebook

nb = notebook.show("entanglement", profile, overrides, options)
