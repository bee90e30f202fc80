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
# Parameters (papermill sets these; None means "the profile's value").
profile = "quick"  # "quick" (about 5 min here), "paper" (the paper's settings: 53 min, announced first) or "smoke" (seconds)
agents = None  # agents per configuration
episodes = None  # episodes per agent, every environment (paper: CartPole 1000, Acrobot 500)
seed = None  # base seed
device = "cpu"  # "cpu", "cuda" or "auto" (CUDA where it measures faster)
overrides = {}  # any config key, dotted, as a dict or "key=value ..." text (as SET= and --set), e.g. "model.n_layers=3 agents=5"
scheduler = None  # a Dask scheduler address such as "tcp://127.0.0.1:8786"; None runs local processes
workers = None  # local worker processes; None uses every core, 0 runs in this kernel
figures_dir = "figures"  # figures, claims.json and run_info.json go to <figures_dir>/<notebook>/
reference = None  # runs to judge against, e.g. "reports/paper/digests"; None: those when profile or overrides differ; False: none
results_dir = "results"  # the results store (shared by all notebooks); relative paths are taken from the project root
stored_only = False  # True: never train; draw only what the store holds and list what is missing

# %%
from study import notebook

nb = notebook.setup("entanglement", profile, agents=agents, episodes=episodes, seed=seed, overrides=overrides,
                    reference=reference, device=device, scheduler=scheduler, workers=workers,
                    results_dir=results_dir, figures_dir=figures_dir, stored_only=stored_only)

# %% [markdown]
# ## The circuits: UQC with 1, 2 and 4 qubits, full and partial encoding, CZ ring on and off
#
# The first two layers, gate names without angles, drawn by PennyLane from `study.pennylane_ref` (the tests'
# gate-by-gate reference); without `pennylane` (`pip install "qrl-study[test]"`) this cell draws nothing.

# %%
nb.circuits();

# %% [markdown]
# ## Fig. 7: returns
#
# **What the paper shows.** The mean return of UQC models with a CZ ring between layers (entanglement) and without it,
# for one qubit and for 2 and 4 qubits with full encoding (every qubit sees every feature) or partial encoding (each
# qubit sees its own share of the features), on CartPole-v0 and Acrobot-v1: with entanglement on the left, without
# on the right, the single-qubit UQC (no CZ ring to switch) in both.
#
# **What to look for.** Without entanglement, full encoding still learns (sub-)optimal policies but partial encoding
# does not: its qubits then lack the other features. A single-qubit UQC can solve CartPole-v0, while Acrobot-v1
# needs more qubits to learn a decent policy. Line style tells the encodings apart, colour the number of qubits; the footer names the profile, the number of agents and what the shading is.

# %%
nb.panels("fig7_uqc_returns")

# %% [markdown]
# ### Gradients (not in the paper's Fig. 7, shown for completeness)

# %%
nb.panels("fig7_uqc_gradients")

# %% [markdown]
# ## Claim 7, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too
# small to tell. With a reference, its numbers and verdict stand beside this run's.

# %%
nb.claims()
