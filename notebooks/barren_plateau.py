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
# # Barren plateau at initialisation (paper Fig. 8)
#
# Variance over uniformly initialised agents (phi, w, b ~ U[0, 2pi]) of the norm of the DQN-loss gradient at the first training step of CartPole-v0, for the full-encoding UQC with n = 2, 4, ..., 16 qubits (L = 5, batch 16, C = 1), with a local cost (two half Z products) and a global cost (Z0...Z(n-1), X0...X(n-1)). Settings: `params/barren_plateau.yaml` (docs/study.md#s6). The first step samples 16 copies of the one stored transition; their MSE equals that of the single transition, which is what is computed (checked in the tests).

# %% tags=["parameters"]
# Parameters (papermill sets these): the profile, what to change in it, and where and how it runs.
profile = "quick"  # "quick" (about 16 s here), "paper" (the paper's settings: 4 min, announced first) or "smoke" (seconds)
overrides = {}  # what the runs compute: the knobs agents (uniformly initialised agents per number of qubits), seed, and any config key, dotted; a dict or the text SET takes, e.g. {"agents": 100, "n_layers": 3}
options = {}  # where and how it runs, not what: device ("cpu", "cuda" or "auto"), scheduler, workers, results_dir, figures_dir, reference, stored_only; help(notebook.RunOptions) says each

# %% [markdown]
# The cell below shows the circuit, each figure with what the paper shows and what to look for, and the paper's
# claims checked on this run; `nb.panels("<panel>")` in a new cell draws one panel again.

# %%
from study import notebook

nb = notebook.show("barren_plateau", profile, overrides, options)
