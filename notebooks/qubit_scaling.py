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
overrides = {}  # any config key, dotted (as --set); naming a sweep axis replaces it. E.g. {"lr.variational": 0.01}

# %%
from study import notebook as nb
from study.studies import qubit_scaling as st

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
# ## Fig. 9: returns and gradients
#
# **What the paper shows.** The full-encoding UQC with n = 2, 4, ..., 12 qubits, per environment: the mean return
# over agents per episode (first graph), then the mean gradient norm and its variance over agents per training step
# before the first agent solved, rolling mean of 100 steps.
#
# **What to look for.** More qubits do not stop the agents from learning. The gradients behave as in Fig. 4 and,
# although a barren plateau would make them vanish exponentially in n, they remain large as the number of qubits
# grows. Colour runs from dark (few qubits) to light-green (most qubits).

# %%
st.panels(results, out, ["fig9_qubit_scaling"]);

# %% [markdown]
# ## The paper's claims, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too small to tell.

# %%
verdicts = st.claims(results)
nb.finish(out, verdicts, info)
