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
# Parameters (papermill sets these; None means "the profile's value").
profile = "quick"  # "quick" (about 16 s here), "paper" (the paper's settings: 4 min, announced first) or "smoke" (seconds)
agents = None  # uniformly initialised agents per number of qubits
seed = None  # base seed
device = "cpu"  # "cpu", "cuda" or "auto" (CUDA where it measures faster)
overrides = {}  # any config key, dotted, as a dict or "key=value ..." text (as SET= and --set); e.g. {"n_layers": 3}
scheduler = None  # a Dask scheduler address such as "tcp://127.0.0.1:8786"; None runs local processes
workers = None  # local worker processes; None uses every core, 0 runs in this kernel
figures_dir = "figures"  # figures, claims.json and run_info.json go to <figures_dir>/<notebook>/
reference = None  # runs to judge against, e.g. "reports/paper/digests"; None: those when profile or overrides differ; False: none
results_dir = "results"  # the results store (shared by all notebooks); relative paths are taken from the project root
stored_only = False  # True: never train; draw only what the store holds and list what is missing

# %%
from study import notebook

nb = notebook.setup("barren_plateau", profile, agents=agents, seed=seed, overrides=overrides,
                    reference=reference, device=device, scheduler=scheduler, workers=workers,
                    results_dir=results_dir, figures_dir=figures_dir, stored_only=stored_only)

# %% [markdown]
# ## The circuit: full-encoding UQC at initialisation, n = 2 to 16
#
# The first two layers, gate names without angles, drawn by PennyLane from `study.pennylane_ref` (the tests'
# gate-by-gate reference); without `pennylane` (`pip install "qrl-study[test]"`) this cell draws nothing.

# %%
nb.circuits();

# %% [markdown]
# ## Fig. 8: variance vs number of qubits
#
# **What the paper shows.** The variance, over 1000 uniformly sampled parameter sets spanning the whole Hilbert
# space, of the norm of the gradient at the first training step, against the number of qubits n, for a global cost
# and a local cost (log scale, with an exponential fit, log Var linear in n, and a polynomial fit, log Var linear in
# log n).
#
# **What to look for.** The global-cost variance decays exponentially with n (a barren plateau at initialisation);
# the local-cost variance decays on the border between polynomial and exponential. Compare with Fig. 9, where the
# gradients during training stay large.

# %%
nb.panels()
nb.study.variance_table(nb.results)

# %% [markdown]
# ### Fits

# %%
nb.study.fit_table(nb.results)

# %% [markdown]
# ## Claim 8, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too
# small to tell. With a reference, its numbers and verdict stand beside this run's.

# %%
nb.claims()
