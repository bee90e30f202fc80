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
overrides = {}  # any config key, dotted (as --set); naming a sweep axis replaces it. E.g. {"dqn.target_every": [50, 100]}

# %%
from study import notebook as nb
from study.studies import target_period as st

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
st.panels(results, out, ["fig5_target_returns_loss"]);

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
st.panels(results, out, ["fig6_target_gradients"]);

# %% [markdown]
# ## The paper's claims, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too small to tell.

# %%
verdicts = st.claims(results)
nb.finish(out, verdicts, info)
