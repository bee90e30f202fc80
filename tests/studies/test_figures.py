"""The figures as the paper draws them: its numbering and panels, every legend naming exactly the runs of
the panels it serves, notes for what a figure leaves out or adds, the data setting inside the supervised
figures, and tick labels that never touch. Drawn from the paper profile's real sweeps (configs and tags),
with small synthetic metrics in place of hours of training."""
from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace as NS

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from study.figures import plots  # noqa: E402
from study.notebook import load  # noqa: E402
from study.studies import study  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
PAPER_FIGURES = {  # study -> the paper's figure numbers it draws (its LaTeX source, arXiv:2401.11555)
    "scaling_ablation": {3, 4}, "target_period": {5, 6}, "entanglement": {7}, "barren_plateau": {8},
    "qubit_scaling": {9}, "supervised": {10, 11},
}
OLD_NAMES = ("fig4_returns", "fig5_gradients", "fig6_returns", "fig6_gradients", "fig7_loss", "fig8_returns",
             "fig8_gradients", "fig9_variance", "fig10_returns", "fig10_gradients", "fig11_performance",
             "fig12_gradients")  # the numbering before the paper's, 4 to 12
ENVS = ("CartPole-v0", "Acrobot-v1")
STEPS = {"CartPole-v0": 36_000, "Acrobot-v1": 48_000}  # as long as the paper runs: five-digit step ticks
EPISODES, STRIDE = 30, 20


def _dqn_metrics(rng, agents: int, steps: int) -> dict:
    """A digest (study.records.digest's layout: per-step series as 20-step block means) of ``steps`` training steps."""
    blocks = steps // STRIDE
    out = {"returns": rng.normal(50, 10, (agents, EPISODES)), "step_stride": np.array(STRIDE),
           "train_steps": np.full(agents, steps), "train_env_step": np.tile(np.arange(blocks) * STRIDE, (agents, 1))}
    for key in ("grad_norm_total", "loss"):
        x = rng.uniform(1, 2, (agents, blocks))
        out |= {key: x, f"{key}.agent_mean": x.mean(0), f"{key}.agent_var": x.var(0)}
    return out


def _supervised_metrics(rng, config) -> dict:
    n, e, m = len(config.qubits), 5, config.models
    out = {"qubits": np.asarray(config.qubits)}
    for f in config.families:
        out |= {f"{f}.{k}": rng.uniform(0.5, 1, (n, e, m)) for k in ("train_acc", "val_acc", "mse", "grad_norm")}
        out[f"{f}.grad_norm_var"] = rng.uniform(0.01, 0.1, (n, e))
    return out


def _bp_metrics(rng, config) -> dict:
    q = np.asarray(config.qubits)
    return {"qubits": q, "grad_norm": rng.normal(1, 1, (len(q), 50)) * np.exp(-0.3 * q)[:, None]}


def runs(name: str) -> list:
    """The paper sweep of a study, each run with small synthetic metrics of its kind."""
    rng = np.random.default_rng(0)
    out = []
    for spec in load(name, "paper").runs:
        c = spec.config
        metrics = (_dqn_metrics(rng, 3, STEPS[c.env]) if spec.kind == "dqn" else _supervised_metrics(rng, c)
                   if spec.kind == "supervised" else _bp_metrics(rng, c))
        out.append(NS(config=c, tags=spec.tags, metrics=metrics, kind=spec.kind))
    return out


@pytest.fixture(scope="module")
def figures():
    """name -> (figure, the runs it was drawn from) for every panel of every study."""
    drawn = {}
    for name in PAPER_FIGURES:
        results = runs(name)
        for panel, draw in study(name).PANELS.items():
            drawn[panel] = (draw(results), results)
    yield drawn
    for fig, _ in drawn.values():
        plt.close(fig)


def _lines(ax) -> list[str]:
    return [line.get_label() for line in ax.get_lines() if not line.get_label().startswith("_")]


def _block(fig, prefix: str) -> tuple[list, list[str]]:
    """The panels whose title starts with ``prefix`` (an environment, a family) and their one legend's labels."""
    axes = [ax for ax in fig.axes if ax.get_title().startswith(prefix)]
    legends = [ax.get_legend() for ax in axes if ax.get_legend() is not None]
    assert len(legends) == 1, f"{prefix}: {len(legends)} legends for {len(axes)} panels"
    return axes, [t.get_text() for t in legends[0].get_texts()]


def _family(r) -> str:
    return plots.family_name(r.config.model.family)


def _scaling_words(m) -> str:
    on = [w for w, flag in (("input", m.input_scaling), ("output", m.output_scaling)) if flag]
    return f"{' + '.join(on)} scaling" if on else "no scaling"


def _check_blocks(fig, results, expected, in_panel=lambda ax, r: True):
    """Per environment: its legend reads exactly ``expected(r)`` of its runs, and every panel draws one line per
    run that belongs in it (in_panel), each labelled as the legend names it."""
    for env in ENVS:
        mine = [r for r in results if r.config.env == env]
        axes, legend = _block(fig, env)
        assert sorted(legend) == sorted({expected(r) for r in mine}), (env, legend)
        for ax in axes:
            want = sorted(expected(r) for r in mine if in_panel(ax, r))
            assert sorted(_lines(ax)) == want, (env, ax.get_title(), _lines(ax))


def test_file_names_follow_the_papers_numbering():
    for name, numbers in PAPER_FIGURES.items():
        panels = study(name).PANELS
        got = {int(re.match(r"fig(\d+)_", p).group(1)) for p in panels}
        assert got == numbers, (name, sorted(panels))
        assert not set(panels) & set(OLD_NAMES), name


def test_no_old_figure_name_is_referenced_or_left_in_the_reference():
    old = re.compile(r"\b(" + "|".join(OLD_NAMES) + r")(_informative_all)?\b")
    texts = [ROOT / "README.md", *ROOT.glob("docs/*.md"), *ROOT.glob("notebooks/*.py"), *ROOT.glob("notebooks/*.ipynb")]
    stale = [str(p.relative_to(ROOT)) for p in texts if old.search(p.read_text())]
    reference = (ROOT / "reports" / "paper" / "figures").rglob("*")
    stale += [str(p.relative_to(ROOT)) for p in reference if old.search(p.name)]
    assert not stale, stale
    panels = {p for name in PAPER_FIGURES for p in study(name).PANELS}
    shown = {p for name in PAPER_FIGURES for caption in study(name).CAPTIONS for p in caption.panels}
    assert shown == panels, shown ^ panels  # every panel is shown under its figure's heading, none unknown


def test_target_period_legends_name_each_environments_own_periods(figures):
    for panel in ("fig5_target_returns_loss", "fig6_target_gradients"):
        fig, results = figures[panel]
        _check_blocks(fig, results, lambda r: f"C = {r.config.dqn.target_every}")
        _, acrobot = _block(fig, "Acrobot-v1")
        assert acrobot == ["C = 100", "C = 1000", "C = 2500", "C = 5000"], acrobot
        # norm above variance (Fig. 6), returns above loss (Fig. 5): one column per environment
        left = sorted((ax for ax in fig.axes if ax.get_title() == "CartPole-v0"), key=lambda a: -a.get_position().y0)
        want = ["return", "loss (MSE)"] if panel.startswith("fig5") else ["mean gradient norm", "variance of the norm"]
        assert [ax.get_ylabel() for ax in left] == want


def test_fig3_splits_baseline_and_reuploading_with_the_four_scalings_each(figures):
    fig, results = figures["fig3_returns"]
    family = {"Skolik baseline": "skolik_baseline", "Skolik re-uploading": "skolik_reuploading"}
    in_panel = lambda ax, r: family[ax.get_title().split(", ", 1)[1]] == r.config.model.family  # noqa: E731
    _check_blocks(fig, results, lambda r: _scaling_words(r.config.model), in_panel)
    assert len(fig.axes) == 4 and all(len(_lines(ax)) == 4 for ax in fig.axes)


def test_fig4_leaves_out_the_models_without_output_scaling_and_says_so(figures):
    fig, results = figures["fig4_gradients"]
    scaled = [r for r in results if r.config.model.output_scaling]
    _check_blocks(fig, scaled, lambda r: f"{_family(r)}, {_scaling_words(r.config.model)}")
    assert "output scaling only" in " ".join(t.get_text() for t in fig.texts)


def test_fig7_separates_with_and_without_entanglement(figures):
    for panel in ("fig7_uqc_returns", "fig7_uqc_gradients"):
        fig, results = figures[panel]

        def in_panel(ax, r):
            m = r.config.model
            return m.family == "uqc_single" or m.entanglement == ax.get_title().endswith("with entanglement")

        _check_blocks(fig, results, lambda r: f"{_family(r)}, n = {r.config.model.n_qubits}", in_panel)
        notes = " ".join(t.get_text() for t in fig.texts)
        assert "single-qubit UQC" in notes and "both panels" in notes
    assert "Not a figure of the paper" in " ".join(t.get_text() for t in figures["fig7_uqc_gradients"][0].texts)


def test_fig9_draws_returns_norm_and_variance_per_environment(figures):
    fig, results = figures["fig9_qubit_scaling"]
    _check_blocks(fig, results, lambda r: f"n = {r.config.model.n_qubits}")
    for env in ENVS:
        axes, _ = _block(fig, env)
        assert [ax.get_ylabel() for ax in sorted(axes, key=lambda a: a.get_position().x0)] == [
            "return", "mean gradient norm", "variance of the norm"]


def test_fig8_legend_names_both_costs_and_their_fits(figures):
    fig, results = figures["fig8_first_step_variance"]
    (ax,) = fig.axes
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == _lines(ax)
    assert [lab for lab in labels if lab.endswith(" cost")] == [f"{r.config.cost} cost" for r in results]


@pytest.mark.parametrize("setting", ["two", "all"])
def test_supervised_figures_say_their_data_setting_and_name_every_n(figures, setting):
    for number, name in ((10, "performance"), (11, "gradients")):
        fig, results = figures[f"fig{number}_{name}_{setting}"]
        assert f"informative={setting}" in fig.get_suptitle(), fig.get_suptitle()
        qubits = {f"n = {n}" for r in results for n in r.config.qubits}
        for family in ("Skolik re-uploading", "UQC, full encoding"):
            axes, legend = _block(fig, family)
            assert sorted(legend) == sorted(qubits) and all(sorted(_lines(ax)) == sorted(qubits) for ax in axes)


def tick_collisions(fig, gap_px: float = 2.0) -> list[str]:
    """Pairs of tick labels (major and minor, per axis) that overlap or come closer than ``gap_px``."""
    fig.set_dpi(130)  # the dpi plots.save writes
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    found = []
    for ax in fig.axes:
        for axis, along in ((ax.xaxis, 0), (ax.yaxis, 1)):
            boxes = sorted(((t.get_window_extent(renderer), t.get_text()) for t in axis.get_ticklabels(which="both")
                            if t.get_visible() and t.get_text()), key=lambda b: b[0].extents[along])
            for (a, ta), (b, tb) in zip(boxes, boxes[1:]):  # neighbours along the axis: the gap between them
                if b.extents[along] - a.extents[along + 2] < gap_px:
                    found.append(f"{ax.get_title()!r} {'xy'[along]}: {ta!r} / {tb!r}")
    return found


def test_tick_labels_never_touch(figures):
    bad = {panel: c for panel, (fig, _) in figures.items() if (c := tick_collisions(fig))}
    assert not bad, bad


def test_the_collision_check_sees_touching_labels():
    fig, ax = plt.subplots(figsize=(2, 2))
    ax.set_xlim(0, 48000)
    ax.set_xticks(np.arange(0, 48001, 6000))
    try:
        assert tick_collisions(fig), "five-digit labels every 6000 on a 2-inch axis must touch"
    finally:
        plt.close(fig)


def test_long_legends_widen_the_figure_not_squeeze_its_panels():
    """16 runs per environment side by side, labelled as entanglement's variants are (about 70 characters), over
    the paper's 1000 CartPole-v0 episodes: the legends take room of their own and the episode ticks stay apart."""
    rng = np.random.default_rng(0)
    results = []
    for env in ENVS:
        for i in range(16):
            c = NS(env=env, agents=3, model=NS(family="uqc"))
            tags = {"choice": ("reference", "alternative")[i // 8], "family": f"UQC, partial encoding {i}",
                    "entanglement": "with entanglement", "qubits": f"n = {2 + i % 2 * 2}"}
            results.append(NS(config=c, tags=tags, kind="dqn",
                              metrics={"returns": rng.normal(50, 10, (3, 1000))}))
    fig = plots.plot_runs(results, ("returns",), envs_across=True, label=lambda r: ", ".join(r.tags.values()),
                          window=10)
    try:
        assert not tick_collisions(fig)
    finally:
        plt.close(fig)


# --------------------------------------------------------------------------- legible at the page's size


def test_shading_stays_inside_each_environments_return_range():
    rng = np.random.default_rng(1)
    results = [NS(config=NS(env=env, agents=3), tags={"qubits": str(n)}, kind="dqn",
                  metrics={"returns": np.clip(rng.normal(mid, 150, (3, 40)), *plots.RETURN_RANGE[env])})
               for env, mid in (("CartPole-v0", 190), ("Acrobot-v1", -480)) for n in (2, 4)]
    fig = plots.plot_returns(results)
    try:
        for ax in fig.axes:
            low, high = plots.RETURN_RANGE[ax.get_title()]
            ys = np.concatenate([p.get_paths()[0].vertices[:, 1] for p in ax.collections])
            assert ys.size and low <= ys.min() and ys.max() <= high, (ax.get_title(), ys.min(), ys.max())
    finally:
        plt.close(fig)


def test_fig9_neighbouring_n_have_distinct_qualitative_colours_and_a_legend_per_row(figures):
    fig, _ = figures["fig9_qubit_scaling"]
    for env in ENVS:
        axes, legend = _block(fig, env)
        colours = [line.get_color() for line in axes[0].get_lines()]
        assert len(set(map(tuple, map(matplotlib.colors.to_rgb, colours)))) == len(colours) == 6
        assert all(matplotlib.colors.to_rgb(c) in plt.get_cmap("tab10").colors for c in colours)
        rows = {ax.get_subplotspec().rowspan.start for ax in axes}
        assert len(rows) == 1, "an environment's panels are one row, with its own legend"


def test_line_styles_carry_markers_so_noisy_curves_stay_apart(figures):
    fig, _ = figures["fig7_uqc_gradients"]
    lines = [ln for ax in fig.axes for ln in ax.get_lines()]
    by_style = {}
    for ln in lines:
        by_style.setdefault(ln.get_linestyle(), set()).add(ln.get_marker())
    assert len(by_style) >= 2 and all(len(m) == 1 and m != {"None"} for m in by_style.values()), by_style
    assert len({m for ms in by_style.values() for m in ms}) == len(by_style), "one marker per line style"


def test_fig11_is_two_panels_wide_so_its_text_is_legible_at_the_page_width(figures):
    for setting in ("two", "all"):
        fig, _ = figures[f"fig11_gradients_{setting}"]
        width, _ = fig.get_size_inches()
        assert width * plots.PNG_DPI <= 1500, "about the width of a report page at 100 dpi, not 2600 px"
