"""Footers are a notebook's own: a figure names the profile and overrides of the notebook that draws it, whatever
other notebooks the process loaded or drew before (issue: after ``notebook.load("scaling_ablation", "smoke")``, a
target_period figure with ``lr.variational=0.01`` read "profile smoke" and lost its override)."""
from __future__ import annotations

from types import SimpleNamespace as NS

import matplotlib.pyplot as plt
import numpy as np

from study import notebook
from study.figures import plots
from study.studies._panels import draw


def _runs(agents: int) -> list:
    rng = np.random.default_rng(0)
    return [NS(config=NS(env="CartPole-v0", agents=agents), tags={"model.entanglement": e},
               metrics={"returns": rng.normal(size=(agents, 7))}) for e in (True, False)]


class _Study:
    """A study with one panel, the returns."""

    PANELS = {"returns": plots.plot_returns}

    @staticmethod
    def panels(results, out, names=None):
        return draw(_Study.PANELS, results, out, names)


def _footers(monkeypatch) -> list[str]:
    """The footer text of every figure plots.save is given, in order (the figure is not written)."""
    seen: list[str] = []

    def save(fig, folder, name, pdf=True):
        seen.append(" ".join(t.get_text() for t in fig.texts))
        plt.close(fig)
        return []

    monkeypatch.setattr(plots, "save", save)
    return seen


def test_two_notebooks_in_one_process_each_get_their_own_footers(monkeypatch, tmp_path):
    seen = _footers(monkeypatch)
    target = notebook.Notebook(_Study, notebook.load("target_period", "quick", {"lr.variational": 0.01}),
                               _runs(2), {}, tmp_path)
    scaling = notebook.Notebook(_Study, notebook.load("scaling_ablation", "smoke"), _runs(3), {}, tmp_path)
    target.panels()
    scaling.panels()
    target.panels()
    first, second, again = seen
    assert "profile quick" in first and "overrides lr.variational=0.01" in first and "2 agents" in first
    assert "profile smoke" in second and "overrides" not in second and "3 agents" in second
    assert again == first, "drawing another notebook in between changes nothing"


def test_a_figure_outside_any_notebook_names_no_profile():
    notebook.load("scaling_ablation", "smoke")  # loading a sweep sets nothing any figure reads
    fig = plots.plot_returns(_runs(2))
    assert "profile" not in " ".join(t.get_text() for t in fig.texts)
    plt.close(fig)


def test_drawing_restores_the_context_it_replaced():
    outer, inner = plots.FigureContext("paper"), plots.FigureContext("smoke", "agents=1")
    with plots.drawing(outer):
        with plots.drawing(inner):
            fig = plots.plot_returns(_runs(2))
            assert "profile smoke; overrides agents=1" in fig.texts[0].get_text()
        fig2 = plots.plot_returns(_runs(2))
        assert fig2.texts[0].get_text().startswith("profile paper;")
    plt.close("all")
