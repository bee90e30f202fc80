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
# Parameters (papermill sets these; None means "the profile's value").
profile = "quick"  # "quick" (about 13 min here), "paper" (the paper's settings: hours, most of them the 12-qubit runs, announced first) or "smoke" (seconds)
agents = None  # agents per configuration
episodes = None  # episodes per agent, every environment (paper: 500 on both)
seed = None  # base seed
device = "cpu"  # "cpu", "cuda" or "auto" (CUDA where it measures faster)
overrides = {}  # any config key, dotted, as a dict or "key=value ..." text (as SET= and --set); e.g. {"lr.variational": 0.01, "dqn.batch_size": 32}
scheduler = None  # a Dask scheduler address such as "tcp://127.0.0.1:8786"; None runs local processes
workers = None  # local worker processes; None uses every core, 0 runs in this kernel
figures_dir = "figures"  # figures, claims.json and run_info.json go to <figures_dir>/<notebook>/
reference = None  # runs to judge against, e.g. "reports/paper/digests"; None: those when profile or overrides differ; False: none
results_dir = "results"  # the results store (shared by all notebooks); relative paths are taken from the project root
stored_only = False  # True: never train; draw only what the store holds and list what is missing

# %%
from study import notebook

nb = notebook.setup("qubit_scaling", profile, agents=agents, episodes=episodes, seed=seed, overrides=overrides,
                    reference=reference, device=device, scheduler=scheduler, workers=workers,
                    results_dir=results_dir, figures_dir=figures_dir, stored_only=stored_only)

# %% [markdown]
# ## The circuit: full-encoding UQC, n = 2 to 12
#
# The first two layers, gate names without angles, drawn by PennyLane from `study.pennylane_ref` (the tests'
# gate-by-gate reference); without `pennylane` (`pip install "qrl-study[test]"`) this cell draws nothing.

# %%
nb.circuits();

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
nb.panels("fig9_qubit_scaling")

# %% [markdown]
# ## Claims 4 and 9, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too
# small to tell. With a reference, its numbers and verdict stand beside this run's.

# %%
nb.claims()
