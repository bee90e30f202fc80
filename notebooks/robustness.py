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
# # Robustness: the paper's verdicts under another seed and another choice
#
# Each variant of `params/robustness.yaml` reruns one paper study with one change, beside the study's own runs: a second master seed (seed 1) for target_period, scaling_ablation, barren_plateau and entanglement; the time limit bootstrapped instead of terminal; more agents for claim 3 on Acrobot; Table 5's Acrobot observables; Tables 4 and 5's target periods for the UQC studies; and, for the supervised study, four more datasets, shared mini-batches and 10, 25 or 100 epochs. Every claim row of the rerun study is judged on both, and each row says whether the two verdicts agree (docs/study.md#s11). These rows are not counted among the reference's verdicts.

# %% tags=["parameters"]
# Parameters (papermill sets these): the profile, what to change in it, and where and how it runs.
profile = "quick"  # "quick" (minutes), "paper" (the paper's settings: hours per variant, `make plan` says how many; announced first) or "smoke" (seconds)
overrides = {}  # what the runs compute, in both the reference and the alternative: the knobs agents, episodes, seed, and any config key, dotted; a dict or the text SET takes, e.g. {"agents": 3}
options = {}  # where and how it runs, not what: device ("cpu", "cuda" or "auto"), scheduler, workers, results_dir, figures_dir, reference, stored_only; help(notebook.RunOptions) says each

# %% [markdown]
# The cell below shows the circuits, each variant's returns beside the reference's, and the paper's claims judged
# under each alternative with the reference's verdict beside it; `nb.panels("<panel>")` in a new cell draws one
# panel again.

# %%
from study import notebook

nb = notebook.show("robustness", profile, overrides, options)
