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
# # Scaling ablation (paper Fig. 3 and 4)
#
# Skolik baseline and data re-uploading models, with trainable input scaling on/off and trainable output scaling on/off, on CartPole-v0 and Acrobot-v1: 10 agents each in the paper profile.
#
# The re-uploading circuit starts and ends with a variational layer, as in the authors' code that produced the figures (the paper's Fig. 2 draws the encoding first). Settings: `params/scaling_ablation.yaml` (docs/study.md#s7). Following the authors' code, time-limit truncation counts as a terminal transition and the recorded gradient norm covers every parameter group, trainable or not (docs/study.md#s4).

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
overrides = {}  # any config key, dotted (as --set); naming a sweep axis replaces it. E.g. {"lr.output_scaling": 0.05}

# %%
from study import notebook as nb
from study.studies import scaling_ablation as st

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
# ## Fig. 3: returns
#
# **What the paper shows.** The mean return over 10 agents per episode of the Skolik baseline (the encoding once, at
# the start) and the data re-uploading model (the encoding repeated in every layer), each with trainable input
# scaling λ and trainable output scaling w_out switched on or off, on CartPole-v0 and Acrobot-v1: the baselines on the left, the re-uploading models on the
# right.
#
# **What to look for.** The paper concludes that data re-uploading, input scaling and output scaling all raise the
# agents' performance: the re-uploading models with both scalings reach CartPole-v0's maximum return of 200 in the
# fewest episodes, and models without output scaling (Q-values confined to [0, 1]) learn least. The lines are the
# mean over agents, rolling mean of 10 episodes, shaded ± one standard deviation. Colour tells the four scaling settings apart; the footer names the profile, the number of agents and what the shading is.

# %%
st.panels(results, out, ["fig3_returns"]);

# %% [markdown]
# ## Fig. 4: gradients
#
# **What the paper shows.** For the models of Fig. 3 with trainable output scaling (the paper leaves out those
# without it: they do not learn), the mean over agents of the gradient norm (left) and the variance of that norm
# over agents (right) at every training step, up to the step where the first agent solved
# the environment, smoothed by a rolling mean of 100 steps (docs/study.md#s5).
#
# **What to look for.** No barren plateau during training: the norm and its variance stay substantial, tend to grow
# while the agents learn, and the data re-uploading models have larger gradients than the baselines.

# %%
st.panels(results, out, ["fig4_gradients"]);

# %% [markdown]
# ## The paper's claims, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too small to tell.

# %%
verdicts = st.claims(results)
nb.finish(out, verdicts, info)
