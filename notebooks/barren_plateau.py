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
# Parameters (papermill overrides these; None means "the profile's value").
profile = "quick"  # "paper" (the paper's exact settings, hours, announced with an estimate), "quick" (minutes) or "smoke" (seconds)
agents = None  # uniformly initialised agents per number of qubits
seed = None  # base seed
device = "cpu"  # "cpu", "cuda" or "auto" (CUDA where it measures faster)
scheduler = None  # a Dask scheduler address such as "tcp://127.0.0.1:8786"; None runs local processes
workers = None  # local worker processes; None uses every core, 0 runs in this kernel
results_dir = "results"  # the results store (shared by all notebooks); relative paths are taken from the project root
figures_dir = "figures"  # figures, claims.json and run_info.json go to <figures_dir>/<notebook>/
stored_only = False  # True: never train; draw only what the store holds and list what is missing
overrides = {}  # any config key, dotted (as --set); naming a sweep axis replaces it. E.g. {"n_layers": 3}

# %%
from study import notebook as nb
from study.studies import barren_plateau as st

sweep = nb.load(st.NAME, profile, {"agents": agents, "seed": seed, "device": device, **overrides})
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
st.panels(results, out)
st.variance_table(results)

# %% [markdown]
# ### Fits

# %%
st.fit_table(results)

# %% [markdown]
# ## The paper's claims, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too small to tell.

# %%
verdicts = st.claims(results)
nb.finish(out, verdicts, info)
