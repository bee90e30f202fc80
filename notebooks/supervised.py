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
# # Supervised make_classification (paper Fig. 10 and 11)
#
# Skolik re-uploading and full-encoding UQC models on n qubits (L = 5) trained on `make_classification` with n features, n = 2, 4, ..., 12: MSE against the one-hot label, batch 32, AMSGrad with the learning rates of the RL study. Settings: `params/supervised.yaml` (docs/study.md#s8); the data, split, feature scaling and output choices the paper leaves open are listed in `src/study/trainers/supervised.py` and docs/study.md#s8.

# %% tags=["parameters"]
# Parameters (papermill overrides these; None means "the profile's value").
profile = "quick"  # "paper" (the paper's exact settings, hours, announced with an estimate), "quick" (minutes) or "smoke" (seconds)
models = None  # independently initialised models per family and n
epochs = None  # training epochs
seed = None  # base seed
device = "cpu"  # "cpu", "cuda" or "auto" (CUDA where it measures faster)
scheduler = None  # a Dask scheduler address such as "tcp://127.0.0.1:8786"; None runs local processes
workers = None  # local worker processes; None uses every core, 0 runs in this kernel
results_dir = "results"  # the results store (shared by all notebooks); relative paths are taken from the project root
figures_dir = "figures"  # figures, claims.json and run_info.json go to <figures_dir>/<notebook>/
stored_only = False  # True: never train; draw only what the store holds and list what is missing
overrides = {}  # any config key, dotted (as --set); naming a sweep axis replaces it. E.g. {"batch_size": 16}

# %%
from study import notebook as nb
from study.studies import supervised as st

sweep = nb.load(st.NAME, profile, {"models": models, "epochs": epochs, "seed": seed, "device": device, **overrides})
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
# ## Fig. 10: accuracy and MSE
#
# **What the paper shows.** Training accuracy, validation accuracy and the MSE cost per epoch of the Skolik data
# re-uploading model and the full-encoding multi-qubit UQC on a binary classification problem with n features on n
# qubits, one line per n; once per data setting (`informative=two`, sklearn's default, and `informative=all`),
# each named above its panels.
#
# **What to look for.** The UQC reaches higher accuracies than the Skolik model, and its accuracies do not fall as
# the number of qubits grows. Colour runs from dark (few qubits) to light-green (most qubits).

# %%
st.panels(results, out, ["fig10_performance_two", "fig10_performance_all"]);

# %% [markdown]
# ## Fig. 11: gradients
#
# **What the paper shows.** The mean gradient norm over models and its variance over models per epoch, for the same
# models and n.
#
# **What to look for.** Without moving targets the gradients do not grow during training as they do in Deep
# Q-Learning (Fig. 4, 9): the paper concludes that the moving targets contribute to the large gradients found
# while training the RL agents.

# %%
st.panels(results, out, ["fig11_gradients_two", "fig11_gradients_all"]);

# %% [markdown]
# ## The paper's claims, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too small to tell.

# %%
verdicts = st.claims(results)
nb.finish(out, verdicts, info)
