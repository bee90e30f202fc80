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
# Parameters (papermill sets these; None means "the profile's value").
profile = "quick"  # "quick" (about 1 min here), "paper" (the paper's settings: 22 min, announced first) or "smoke" (seconds)
models = None  # independently initialised models per family and n
epochs = None  # training epochs
seed = None  # base seed
device = "cpu"  # "cpu", "cuda" or "auto" (CUDA where it measures faster)
overrides = {}  # any config key, dotted, as a dict or "key=value ..." text (as SET= and --set); e.g. {"batch_size": 16}
scheduler = None  # a Dask scheduler address such as "tcp://127.0.0.1:8786"; None runs local processes
workers = None  # local worker processes; None uses every core, 0 runs in this kernel
figures_dir = "figures"  # figures, claims.json and run_info.json go to <figures_dir>/<notebook>/
reference = None  # runs to judge against, e.g. "reports/paper/digests"; None: those when profile or overrides differ; False: none
results_dir = "results"  # the results store (shared by all notebooks); relative paths are taken from the project root
stored_only = False  # True: never train; draw only what the store holds and list what is missing

# %%
from study import notebook

nb = notebook.setup("supervised", profile, models=models, epochs=epochs, seed=seed, overrides=overrides,
                    reference=reference, device=device, scheduler=scheduler, workers=workers,
                    results_dir=results_dir, figures_dir=figures_dir, stored_only=stored_only)

# %% [markdown]
# ## The circuits: Skolik data re-uploading and full-encoding UQC, n = 2 to 12
#
# The first two layers, gate names without angles, drawn by PennyLane from `study.pennylane_ref` (the tests'
# gate-by-gate reference); without `pennylane` (`pip install "qrl-study[test]"`) this cell draws nothing.

# %%
nb.circuits();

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
nb.panels("fig10_performance_two", "fig10_performance_all")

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
nb.panels("fig11_gradients_two", "fig11_gradients_all")

# %% [markdown]
# ## Claim 10, checked on this run
#
# Each verdict is computed from the runs above (docs/study.md#s9-judging); `not enough data` means the profile is too
# small to tell. With a reference, its numbers and verdict stand beside this run's.

# %%
nb.claims()
