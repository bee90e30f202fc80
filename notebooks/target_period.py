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
# Parameters (papermill sets these; None means "the profile's value").
profile = "quick"  # "quick" (about 1.5 min here), "paper" (the paper's settings: 16 min, announced first) or "smoke" (seconds)
agents = None  # agents per configuration
episodes = None  # episodes per agent, every environment (paper: 300 on both)
seed = None  # base seed
device = "cpu"  # "cpu", "cuda" or "auto" (CUDA where it measures faster)
overrides = {}  # any config key, dotted, as a dict or "key=value ..." text (as SET= and --set); naming the C axis replaces it: {"dqn.target_every": [50, 100]}
scheduler = None  # a Dask scheduler address such as "tcp://127.0.0.1:8786"; None runs local processes
workers = None  # local worker processes; None uses every core, 0 runs in this kernel
figures_dir = "figures"  # figures, claims.json and run_info.json go to <figures_dir>/<notebook>/
reference = None  # runs to judge against, e.g. "reports/paper/digests"; None: those when profile or overrides differ; False: none
results_dir = "results"  # the results store (shared by all notebooks); relative paths are taken from the project root
stored_only = False  # True: never train; draw only what the store holds and list what is missing

# %%
from study import notebook

nb = notebook.setup("target_period", profile, agents=agents, episodes=episodes, seed=seed, overrides=overrides,
                    reference=reference, device=device, scheduler=scheduler, workers=workers,
                    results_dir=results_dir, figures_dir=figures_dir, stored_only=stored_only)

# %% [markdown]
# ## The circuit: Skolik data re-uploading with both scalings
#
# The first two layers, gate names without angles, drawn by PennyLane from `study.pennylane_ref` (the tests'
# gate-by-gate reference); without `pennylane` (`pip install "qrl-study[test]"`) this cell draws nothing.

# %%
nb.circuits();

# %% [markdown]
# ## Fig. 5: returns and loss
#
# **What the paper shows.** The data re-uploading model with both scalings trainable, trained with increasing
# target-network update periods C (the target network copies the online one every C steps): per environment, the
# mean return per episode (top) and the TD loss per training step (bottom; mean over agents, rolling mean over 100
# training steps, log scale).
#
# **What to look for.** Larger C converges more slowly, while C = 1 (no target network) does as well as moderate
# C. The loss peaks fall as C grows: the paper reads the instability of moving targets (small C) as what drives the
# loss, and with it the gradients of Fig. 6, up. Colour runs from dark (small C) to light (large C); each
# environment has its own values of C and its own legend.

# %%
nb.panels("fig5_target_returns_loss")

# %% [markdown]
# ## Fig. 6: gradients
#
# **What the paper shows.** For the same runs, the mean gradient norm over agents (top) and its variance over agents
# (bottom) per training step, before the first agent solved, rolling mean over 100 training steps.
#
# **What to look for.** Small C (targets that move at every step) gives the largest, most erratic gradient norms and
# variances, yet those agents learn about as fast as with larger C; increasing C makes the gradients more
# controlled, as it does the loss.

# %%
nb.panels("fig6_target_gradients")

# %% [markdown]
# ## Claim 6, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too
# small to tell. With a reference, its numbers and verdict stand beside this run's.

# %%
nb.claims()
