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
# Parameters (papermill overrides these; None means "the profile's value").
profile = "quick"  # "paper" (the paper's exact settings, hours, announced with an estimate), "quick" (minutes) or "smoke" (seconds)
agents = None  # agents per configuration
episodes = None  # episodes per agent, every environment
seed = None  # base seed
device = "cpu"  # "cpu", "cuda" or "auto" (CUDA where it measures faster)
scheduler = None  # a Dask scheduler address such as "tcp://127.0.0.1:8786"; None runs local processes
workers = None  # local worker processes; None uses every core, 0 runs in this kernel
results_dir = "results"  # the results store (shared by all notebooks); relative paths are taken from the project root
figures_dir = "figures"  # figures, claims.json and run_info.json go to <figures_dir>/<notebook>/
stored_only = False  # True: never train; draw only what the store holds and list what is missing
overrides = {}  # any config key, dotted (as --set); naming a sweep axis replaces it. E.g. {"model.n_layers": 3}

# %%
from study import notebook as nb
from study.studies import entanglement as st

sweep = nb.load(st.NAME, profile, {"agents": agents, "dqn.episodes": episodes, "seed": seed, "device": device, **overrides})
print(f"{sweep.description}: {len(sweep.runs)} runs, profile {profile!r}")
results, info = nb.run(sweep, results_dir, scheduler=scheduler, workers=workers, stored_only=stored_only)
out = nb.output_folder(figures_dir, st.NAME)

# %% [markdown]
# ## The circuits
#
# One drawing per model family of this notebook (the first two layers; gate names without angles), drawn by
# PennyLane from `study.pennylane_ref`, the independent gate-by-gate reference the tests compare the fast simulator
# with. Where `pennylane` is not installed (`pip install "qrl-study[test]"`), this cell says so and draws nothing.

# %%
from study import draw

draw.draw_circuits(sweep);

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
st.panels(results, out, ["fig7_uqc_returns"]);

# %% [markdown]
# ### Gradients (not in the paper's Fig. 7, shown for completeness)

# %%
st.panels(results, out, ["fig7_uqc_gradients"]);

# %% [markdown]
# ## The paper's claims, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too small to tell.

# %%
verdicts = st.claims(results)
nb.finish(out, verdicts, info)
