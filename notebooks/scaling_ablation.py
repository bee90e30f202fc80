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
# Parameters (papermill sets these; None means "the profile's value").
profile = "quick"  # "quick" (about 2 min here), "paper" (the paper's settings: 45 min, announced first) or "smoke" (seconds)
agents = None  # agents per configuration
episodes = None  # episodes per agent, every environment (paper: CartPole 1000, Acrobot 500)
seed = None  # base seed
device = "cpu"  # "cpu", "cuda" or "auto" (CUDA where it measures faster)
overrides = {}  # any config key, dotted, as a dict or "key=value ..." text (as SET= and --set); e.g. {"lr.output_scaling": 0.05}
scheduler = None  # a Dask scheduler address such as "tcp://127.0.0.1:8786"; None runs local processes
workers = None  # local worker processes; None uses every core, 0 runs in this kernel
figures_dir = "figures"  # figures, claims.json and run_info.json go to <figures_dir>/<notebook>/
reference = None  # runs to judge against, e.g. "reports/paper/digests"; None: those when profile or overrides differ; False: none
results_dir = "results"  # the results store (shared by all notebooks); relative paths are taken from the project root
stored_only = False  # True: never train; draw only what the store holds and list what is missing

# %%
from study import notebook

nb = notebook.setup("scaling_ablation", profile, agents=agents, episodes=episodes, seed=seed, overrides=overrides,
                    reference=reference, device=device, scheduler=scheduler, workers=workers,
                    results_dir=results_dir, figures_dir=figures_dir, stored_only=stored_only)

# %% [markdown]
# ## The circuits: Skolik baseline and data re-uploading, 4 qubits, 5 layers
#
# The first two layers, gate names without angles, drawn by PennyLane from `study.pennylane_ref` (the tests'
# gate-by-gate reference); without `pennylane` (`pip install "qrl-study[test]"`) this cell draws nothing.

# %%
nb.circuits();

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
nb.panels("fig3_returns")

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
nb.panels("fig4_gradients")

# %% [markdown]
# ## Claims 1 to 5, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too
# small to tell. With a reference, its numbers and verdict stand beside this run's.

# %%
nb.claims()
