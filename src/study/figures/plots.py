"""The paper's RL and supervised panels, drawn from stored results (no training here).

Every RL function takes results (objects with ``.config``, ``.metrics`` and the
sweep ``.tags``) and returns a matplotlib Figure with one block of panels per
environment, split into the paper's panels (:func:`plot_runs`); :func:`save`
writes it as PNG and PDF, without dates. Figures follow the paper's wording:
legends in words (``Skolik re-uploading, input + output scaling``), one per
block, outside the data; where runs differ in two factors, line style tells the
first apart and colour the rest; every figure carries a footer with the profile,
the number of agents, what the shading or smoothing is, and what it leaves out of
or adds to the paper's figure.
"""
from __future__ import annotations

import contextlib
import textwrap
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import FuncFormatter, MaxNLocator

from ..base.fileio import atomic_path
from ..numerics import circuits
from ..records.metrics import gradient_stats, loss_curve, return_stats, rolling_mean

STYLES = ("-", "--", ":", "-.")
NO_DATES = {"png": {}, "pdf": {"CreationDate": None, "ModDate": None}}  # savefig metadata: matplotlib dates PDFs only
FOOTER_WIDTH = 190  # characters per footer line


@dataclass(frozen=True)
class FigureContext:
    """What every footer of a notebook's figures names besides the figure's own text: the profile, the config
    overrides (``lr.variational=0.01``) and, for a comparison, what the grey dashed lines are. A notebook owns
    one (``study.notebook.Notebook.context``) and draws its panels inside :func:`drawing`; a figure drawn outside
    any names none of them."""

    profile: str | None = None
    overrides: str = ""
    versus: str = ""


NO_CONTEXT = FigureContext()  # a figure drawn outside any notebook
_DRAWING: ContextVar[FigureContext | None] = ContextVar("study_figure_context", default=None)


@contextlib.contextmanager
def drawing(context: FigureContext) -> Iterator[FigureContext]:
    """Every figure drawn inside the ``with`` block names ``context`` in its footer; the context before the block
    comes back after it (a ContextVar: each thread and task keeps its own), so two notebooks in one process never
    see each other's."""
    token = _DRAWING.set(context)
    try:
        yield context
    finally:
        _DRAWING.reset(token)


def family_name(family: str) -> str:
    """The paper's name of a model family id."""
    label = circuits.get(family).label if family in circuits.names() else None
    return label or family.replace("_", " ")


def _scaling(tags: dict) -> str | None:
    """``input + output scaling`` / ``input scaling`` / ``output scaling`` / ``no scaling`` from the tags."""
    found = {k.split(".")[-1]: v for k, v in tags.items() if k.split(".")[-1] in ("input_scaling", "output_scaling")}
    if not found:
        return None
    on = [k.split("_")[0] for k in ("input_scaling", "output_scaling") if found.get(k)]
    return f"{' + '.join(on)} scaling" if on else "no scaling"


def _tag_words(short: str, value) -> str:
    if short == "family":
        return family_name(str(value))
    if short == "entanglement":
        return "with entanglement" if value else "no entanglement"
    if short in ("qubits", "n_qubits"):
        return f"n = {value}"
    if short == "target_every":
        return f"C = {value}"
    if isinstance(value, bool):
        return f"{short.replace('_', ' ')} {'on' if value else 'off'}"
    return f"{short.replace('_', ' ')} = {value}"


def describe(result, skip: Sequence[str] = ()) -> str:
    """A legend label in the paper's words: what distinguishes a run within its panel (tags whose short
    name is in ``skip`` are named by the panel title instead)."""
    tags = {k: v for k, v in (getattr(result, "tags", None) or {}).items() if k.split(".")[-1] not in skip}
    if not tags:
        m = result.config.model
        return f"{family_name(m.family)}, n = {m.n_qubits}"
    parts, scaling = [], _scaling(tags)
    for key, value in tags.items():
        short = key.split(".")[-1]
        if short in ("input_scaling", "output_scaling"):
            if scaling is not None:
                parts.append(scaling)
                scaling = None
            continue
        parts.append(_tag_words(short, value))
    return ", ".join(parts)


def by_env(results: Iterable) -> dict[str, list]:
    """Results grouped by environment id, in first-seen order."""
    out: dict[str, list] = {}
    for r in results:
        out.setdefault(r.config.env, []).append(r)
    return out


def _factor_tags(result, skip: Sequence[str]) -> dict:
    """A run's tags as plotting factors: input and output scaling are one factor (four settings, four
    colours, as the paper draws them); tags in ``skip`` are left out."""
    tags = {k: v for k, v in (getattr(result, "tags", None) or {}).items() if k.split(".")[-1] not in skip}
    scaling, out = _scaling(tags), {}
    for key, value in tags.items():
        if key.split(".")[-1] in ("input_scaling", "output_scaling"):
            out.setdefault("scaling", scaling)
        else:
            out[key] = value
    return out


def _factors(results, skip: Sequence[str] = ()) -> tuple[list, list]:
    """(style key, colour key) per run: the first varying tag sets the line style when two or more vary."""
    tags = [_factor_tags(r, skip) for r in results]
    varying = [k for k in dict.fromkeys(k for t in tags for k in t) if len({repr(t.get(k)) for t in tags}) > 1]
    first, rest = (varying[0], varying[1:]) if len(varying) >= 2 else (None, varying)
    style = [repr(t.get(first)) if first else None for t in tags]
    return style, [tuple(t.get(k) for k in rest) for t in tags]


MARKERS = ("o", "s", "^", "D")  # with the line styles: a marker every tenth of a line tells noisy curves apart
QUALITATIVE = "tab10"  # neighbouring values (n = 2, 4, 6; C = 500, 1000) in colours that are easy to tell apart
RETURN_RANGE = {"CartPole-v0": (0.0, 200.0), "CartPole-v1": (0.0, 500.0), "Acrobot-v1": (-500.0, 0.0)}
"""The returns an episode can have (study.numerics.envs: +1 a step up to 200 or 500 steps; -1 a step up to 500):
the ± 1 std shading is clipped to it."""


def palette(n: int) -> list:
    """``n`` colours: the qualitative tab10 up to ten (the default cycle's order), else viridis without its
    yellow end (unreadable on white)."""
    if n <= 10:
        return list(plt.get_cmap(QUALITATIVE).colors[:n])
    cmap = plt.get_cmap("viridis")
    return [cmap(0.8 * i / (n - 1)) for i in range(n)]


def styles(results, skip: Sequence[str] = ()) -> list[dict]:
    """matplotlib line properties per run: colour per colour key (qualitative, :func:`palette`), line style and
    marker per style key (tags in ``skip``, which the panels split on, set neither)."""
    style_keys, colour_keys = _factors(results, skip)
    colours = list(dict.fromkeys(repr(c) for c in colour_keys))
    shades = palette(len(colours))
    style_of = {k: i for i, k in enumerate(dict.fromkeys(style_keys))}
    out = []
    for s, c in zip(style_keys, colour_keys):
        st = {"color": shades[colours.index(repr(c))], "linestyle": "-"}
        if s is not None:
            i = style_of[s]
            st.update(linestyle=STYLES[i % len(STYLES)], marker=MARKERS[i % len(MARKERS)])
        out.append(st)
    return out


def _agents(results) -> str:
    counts = sorted({getattr(r.config, "agents", None) for r in results} - {None})
    return "/".join(map(str, counts)) or "?"


def footer(fig: plt.Figure, text: str, context: FigureContext | None = None) -> None:
    """A footer below the axes: profile and overrides, then ``text`` (agents, shading, smoothing; a second line,
    after a newline, says what the figure leaves out of or adds to the paper's), then what a comparison draws
    in grey. ``context`` (default: that of the enclosing :func:`drawing`) names the profile, overrides and
    comparison."""
    context = context or _DRAWING.get() or NO_CONTEXT
    profile, overrides, versus = context.profile, context.overrides, context.versus
    line = "; ".join(x for x in (f"profile {profile}" if profile else "",
                                 f"overrides {overrides}" if overrides else "", text) if x)
    line += f"\n{versus}" if versus else ""
    line = "\n".join(textwrap.fill(part, FOOTER_WIDTH) for part in line.split("\n"))
    fig.text(0.01, 0.0, line, ha="left", va="top", fontsize=7, color="0.35", linespacing=1.5)


def _block_legend(fig: plt.Figure, axes: list) -> None:
    """One legend per block of panels (an environment, a model family), right of the block's top-right
    panel and outside the curves: the labels of every line drawn in the block, each once."""
    found: dict[str, Any] = {}
    for ax in axes:
        handles, labels = ax.get_legend_handles_labels()
        for h, lab in zip(handles, labels):
            found.setdefault(lab, h)
    if found:
        top = min(ax.get_subplotspec().rowspan.start for ax in axes)
        right = max((ax for ax in axes if ax.get_subplotspec().rowspan.start == top),
                    key=lambda ax: ax.get_subplotspec().colspan.stop)
        right.legend(list(found.values()), list(found), loc="upper left", bbox_to_anchor=(1.02, 1.0),
                     fontsize=7, frameon=False, borderaxespad=0.0)


def _legend_inches(labels) -> float:
    """About how wide a block legend of these labels is (7-point text): the figure widens by it, so that the
    panels keep their width and their tick labels never touch however long the labels are."""
    return 0.3 + 0.055 * max((len(t) for t in labels), default=0)


def _integer_x(*axes) -> None:
    """Whole-number ticks on episode and step axes, also when a curve has a single point."""
    for ax in axes:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))


def _thousands(value: float, _pos=None) -> str:
    """Training-step tick labels: 12000 -> 12k, short enough never to touch their neighbours."""
    return f"{value / 1000:g}k" if abs(value) >= 1000 else f"{value:g}"


# what each metric of an RL run draws: x label, y label, log scale when positive
METRICS = {
    "returns": ("episode", "return", False),
    "norm": ("training step", "mean gradient norm", True),
    "var": ("training step", "variance of the norm", True),
    "loss": ("training step", "loss (MSE)", True),
}


def _curve(r, metric: str, window: int, steps_window: int, cache: dict):
    """(y, band or None) of one run: returns with ± 1 std over agents, or a per-training-step statistic."""
    if metric == "returns":
        mean, std = return_stats(r.metrics["returns"])
        return rolling_mean(mean, window), rolling_mean(std, window)
    if metric == "loss":
        return loss_curve(r.metrics, steps_window), None
    if id(r) not in cache:
        cache[id(r)] = gradient_stats(r.metrics, steps_window)
    return cache[id(r)][metric == "var"], None


def _panel(ax, runs, line_styles, metric: str, label: Callable, window: int, steps_window: int, cache: dict):
    xlabel, ylabel, log = METRICS[metric]
    for k, (r, st) in enumerate(zip(runs, line_styles)):
        y, band = _curve(r, metric, window, steps_window, cache)
        if not y.size:
            continue
        x = np.arange(1, len(y) + 1)
        every = max(1, len(x) // 10)
        marks = {"marker": st.get("marker") or ("o" if len(x) == 1 else None), "markersize": 3.5,
                 "markevery": (k * every // max(1, len(runs)) % every, every), "markerfacecolor": "white"}
        ax.plot(x, y, lw=1.2 if band is not None else 1.1, label=label(r), color=st["color"],
                linestyle=st["linestyle"], **marks)
        if band is not None:
            low, high = RETURN_RANGE.get(str(getattr(r.config, "env", "")), (-np.inf, np.inf))
            ax.fill_between(x, np.clip(y - band, low, high), np.clip(y + band, low, high), color=st["color"],
                            alpha=0.12, lw=0)
    lengths = [len(line.get_xdata()) for line in ax.get_lines()]
    if not lengths or max(lengths) <= 1:  # nothing, or one point per line: say so rather than show a dot
        what = METRICS[metric][0]
        text = ("no runs" if not runs else f"too short to show anything: {max(lengths, default=0)} {what} per line"
                if lengths else f"too short to show anything: no {what} recorded")
        ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.4", fontsize=8,
                wrap=True)
    ax.set(xlabel=xlabel, ylabel=ylabel)
    if log and any(np.isfinite(y).any() and np.nanmin(y) > 0
                   for y in (np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines())):
        ax.set_yscale("log")
    _integer_x(ax)
    if xlabel == "training step":  # steps 1, 2, 5 x 10^k only (no 2.5k, 7.5k): short labels that never touch
        ax.xaxis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 5, 10], integer=True, min_n_ticks=1))
        ax.xaxis.set_major_formatter(FuncFormatter(_thousands))


def _panel_keys(results, split: Callable | None) -> list[str]:
    """The panel titles a split gives, in first-seen order (one untitled panel without a split)."""
    if split is None:
        return [""]
    return list(dict.fromkeys(k for r in results for k in _keys(split(r))))


def _keys(value) -> tuple:
    return (value,) if isinstance(value, str) else tuple(value)


def plot_runs(results, metrics: Sequence[str] = ("returns",), split: Callable | None = None,
              skip: Sequence[str] = (), metrics_down: bool = False, envs_across: bool = False,
              label: Callable | None = None, window: int = 1, steps_window: int = 100, note: str = "") -> plt.Figure:
    """One block of panels per environment (stacked, or side by side with ``envs_across``): the
    ``metrics`` (a row each with ``metrics_down``, else a column each) times the panels of ``split``
    (run -> panel title, or several titles for a run drawn in more than one panel). ``skip``: tags the
    split names, left out of labels and styles. Legends: one per block (:func:`_block_legend`).
    ``note``, in the footer, says what the figure leaves out of or adds to the paper's."""
    groups = by_env(results)
    keys = _panel_keys(results, split)
    rows_b = len(metrics) if metrics_down else 1
    cols_b = len(keys) * (1 if metrics_down else len(metrics))
    n_env = len(groups)
    rows, cols = (rows_b, cols_b * n_env) if envs_across else (rows_b * n_env, cols_b)
    width = 3.6 if cols_b * (n_env if envs_across else 1) > 2 else 4.6
    label = label or (lambda r: describe(r, skip))
    legends = (n_env if envs_across else 1) * _legend_inches(label(r) for r in results)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols + max(2.8, legends), 2.9 * rows), squeeze=False,
                             layout="constrained")
    cache: dict = {}
    for b, (env, runs) in enumerate(groups.items()):
        r0, c0 = (0, b * cols_b) if envs_across else (b * rows_b, 0)
        line_styles = dict(zip(map(id, runs), styles(runs, skip)))
        block = []
        for i, metric in enumerate(metrics):
            for j, key in enumerate(keys):
                row, col = (r0 + i, c0 + j) if metrics_down else (r0, c0 + i * len(keys) + j)
                ax = axes[row, col]
                shown = [r for r in runs if split is None or key in _keys(split(r))]
                _panel(ax, shown, [line_styles[id(r)] for r in shown], metric, label, window, steps_window, cache)
                ax.set_title(", ".join(x for x in (env, key) if x), fontsize=10)
                block.append(ax)
        _block_legend(fig, block)
    footer(fig, _footer_text(results, metrics, window, steps_window) + (f"\n{note}" if note else ""))
    return fig


def _footer_text(results, metrics, window: int, steps_window: int) -> str:
    parts = [f"{_agents(results)} agents per line"]
    if "returns" in metrics:
        smooth = f", rolling mean over {window} episodes" if window > 1 else ""
        parts.append(f"returns: mean over agents, shading ± 1 std over agents{smooth}")
    if {"norm", "var"} & set(metrics):
        parts.append(f"gradients: mean and variance over agents of the gradient norm, rolling mean over "
                     f"{steps_window} training steps, up to the step where the first agent stopped training")
    if "loss" in metrics:
        parts.append(f"loss: mean over agents, rolling mean over {steps_window} training steps")
    return "; ".join(parts)


def plot_returns(results, label: Callable | None = None, window: int = 1, **layout) -> plt.Figure:
    """Mean return +- std over agents per episode, a block per environment (plot_runs' ``layout``)."""
    return plot_runs(results, ("returns",), label=label, window=window, **layout)


def plot_gradients(results, label: Callable | None = None, window: int = 100, **layout) -> plt.Figure:
    """Rolling mean over agents of the gradient norm and its variance over agents per training step,
    before the first agent solved (docs/study.md#s5), a block per environment."""
    return plot_runs(results, ("norm", "var"), label=label, steps_window=window, **layout)


PNG_COLOURS = 256  # a palette PNG: a third of the RGBA file's bytes, the same to the eye at this resolution
PNG_DPI = 130


def palette_png(fig: plt.Figure, dpi: int = PNG_DPI, colours: int = PNG_COLOURS) -> bytes:
    """``fig`` as an optimised 8-bit palette PNG (no text chunks, so no date): matplotlib's RGBA rendering,
    quantised by median cut without dithering, which keeps lines and text sharp."""
    import io

    from PIL import Image  # matplotlib's own dependency

    raw = io.BytesIO()
    fig.savefig(raw, dpi=dpi, bbox_inches="tight", format="png", metadata=NO_DATES["png"])
    image = Image.open(raw).convert("RGB")
    small = image.quantize(colors=colours, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    out = io.BytesIO()
    small.save(out, format="PNG", optimize=True)
    return out.getvalue()


def save(fig: plt.Figure, folder: str | Path, name: str, pdf: bool = True) -> list[Path]:
    """Write fig as <folder>/<name>.png (a palette PNG, :func:`palette_png`) and, with ``pdf``, .pdf (each
    written, then renamed into place); closes nothing. The figure remembers its PNG (``fig.saved_png``), so a
    notebook names that file and its HTML export links it instead of embedding a second copy.

    No creation date or other time in either file: the same figure gives the same bytes
    (docs/study.md#s5-same-bytes)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf") if pdf else ("png",):
        final = folder / f"{name}.{ext}"
        with atomic_path(final) as tmp:
            if ext == "png":
                tmp.write_bytes(palette_png(fig))
            else:
                fig.savefig(tmp, dpi=PNG_DPI, bbox_inches="tight", format=ext, metadata=NO_DATES[ext])
        paths.append(final)
    fig.saved_png = paths[0]
    return paths


# --------------------------------------------------------------------------- Fig. 8, 10, 11


def plot_variance_scaling(curves: dict[str, dict], samples: int | None = None) -> plt.Figure:
    """Var over agents of the first-step gradient norm vs n, log scale, with the exponential and
    polynomial fits of each cost (paper Fig. 8). curves maps a cost name to barren_plateau.analyse()."""
    fig, ax = plt.subplots(figsize=(7.8, 4.0), layout="constrained")
    for name, a in curves.items():
        q, var = np.asarray(a["qubits"], float), np.asarray(a["variance"], float)
        (line,) = ax.plot(q, var, "o-", lw=1.2, label=f"{name} cost")
        grid = np.linspace(q.min(), q.max(), 100)
        for kind, style, xs in (("exponential", "--", grid), ("polynomial", ":", np.log(grid))):
            fit = a.get(kind)
            if fit is not None:
                ax.plot(grid, np.exp(fit.slope * xs + fit.intercept), style, color=line.get_color(), lw=1,
                        label=f"{name} cost, {kind} fit (R$^2$ = {fit.r2:.3f})")
    ax.set(yscale="log", xlabel="qubits n", ylabel="variance of the gradient norm",
           title="First training step, CartPole-v0")
    _integer_x(ax)
    _block_legend(fig, [ax])
    what = f"{samples} uniformly sampled parameter sets per n" if samples else "variance over sampled parameter sets"
    footer(fig, f"{what}; dashed: exponential fit, dotted: polynomial fit")
    return fig


def _per_n(ax, metrics: dict, family: str, key: str, reduce=lambda v: np.nanmean(v, axis=-1)):
    qubits = np.asarray(metrics["qubits"])
    for i, (n, colour) in enumerate(zip(qubits, palette(len(qubits)))):
        values = reduce(metrics[f"{family}.{key}"][i])
        every = max(1, len(values) // 8)
        ax.plot(np.arange(1, len(values) + 1), values, color=colour, lw=1.2, label=f"n = {n}",
                marker=MARKERS[i % len(MARKERS)], markersize=3, markevery=(i % every, every))
    _integer_x(ax)


def _models(metrics: dict, family: str) -> str:
    for key in (f"{family}.train_acc", f"{family}.grad_norm"):
        if key in metrics and np.ndim(metrics[key]) == 3:
            return str(np.shape(metrics[key])[-1])
    return "?"


def _supervised(metrics: dict, families, panels, setting: str, footer_text: str) -> plt.Figure:
    """One row per model family (the paper's subfigures; two rows of two panels where there are four), one panel
    per (key, title, y label, reduce, log) entry of ``panels``, a legend per family; the data setting is the
    figure's title, so the image says which data it shows."""
    fams = [f for f in families if f"{f}.{panels[0][0]}" in metrics]
    cols = len(panels) if len(panels) <= 3 else 2  # four panels as two rows of two: legible at the page's width
    rows = -(-len(panels) // cols)
    fig, grid = plt.subplots(rows * len(fams), cols, figsize=(4.6 * cols + 1.6, 3.0 * rows * len(fams)),
                             squeeze=False, layout="constrained")
    blocks = [list(grid[i * rows:(i + 1) * rows].flat) for i in range(len(fams))]
    for ax in (ax for block in blocks for ax in block[len(panels):]):  # an odd panel count leaves one cell
        ax.remove()
    blocks = [block[:len(panels)] for block in blocks]
    for row, family in zip(blocks, fams):
        for ax, (key, title, ylabel, reduce, log) in zip(row, panels):
            _per_n(ax, metrics, family, key, reduce)
            ax.set(xlabel="epoch", ylabel=ylabel)
            ax.set_title(f"{family_name(family)}: {title}", fontsize=10)
            if log:
                ax.set_yscale("log")
        _block_legend(fig, list(row))
    if setting:
        fig.suptitle(f"make_classification, {setting}", fontsize=11)
    models = "/".join(dict.fromkeys(_models(metrics, f) for f in fams))
    footer(fig, f"{models} models per line; {footer_text} (no shading)")
    return fig


def plot_supervised_choices(curves: dict[str, dict[str, dict]], families=("skolik_reuploading", "uqc_full"),
                            note: str = "") -> plt.Figure:
    """Final validation accuracy per n, mean +- standard error over models, a panel per data setting:
    ``curves`` maps a choice ("reference", "alternative") to setting -> merged metrics; the reference's
    lines are solid, the other choice's dashed (robustness, docs/study.md#s11)."""
    settings = list(dict.fromkeys(s for by_setting in curves.values() for s in by_setting))
    fig, axes = plt.subplots(1, max(1, len(settings)), figsize=(4.8 * max(1, len(settings)) + 1.6, 3.2),
                             squeeze=False, layout="constrained")
    for ax, setting in zip(axes[0], settings):
        for (choice, by_setting), style in zip(curves.items(), ("-", "--", ":")):
            m = by_setting.get(setting) or {}
            for i, family in enumerate(families):
                if f"{family}.val_acc" not in m:
                    continue
                final = np.asarray(m[f"{family}.val_acc"], dtype=float)[:, -1, :]  # (n, models) at the last epoch
                se = final.std(-1, ddof=1) / np.sqrt(final.shape[-1]) if final.shape[-1] > 1 else None
                ax.errorbar(np.asarray(m["qubits"]), final.mean(-1), yerr=se, ls=style, marker="o", ms=3,
                            color=f"C{i}", capsize=2, label=f"{family_name(family)}, {choice}")
        ax.set(xlabel="qubits n", ylabel="final validation accuracy", title=f"informative={setting}")
        _integer_x(ax)
    _block_legend(fig, list(axes[0]))
    footer(fig, "mean +- standard error over models at the last epoch; solid: reference, dashed: the other choice"
           + (f"\n{note}" if note else ""))
    return fig


def plot_supervised_performance(metrics: dict, families=("skolik_reuploading", "uqc_full"),
                                setting: str = "") -> plt.Figure:
    """Training accuracy, validation accuracy and training MSE per epoch, one line per n (paper Fig. 10);
    ``setting`` (the data it was trained on) is written above the panels."""
    mean = lambda v: np.nanmean(v, axis=-1)  # noqa: E731
    panels = (("train_acc", "training accuracy", "training accuracy", mean, False),
              ("val_acc", "validation accuracy", "validation accuracy", mean, False),
              ("mse", "MSE", "MSE", mean, False))
    return _supervised(metrics, families, panels, setting, "mean over models")


def plot_supervised_gradients(metrics: dict, families=("skolik_reuploading", "uqc_full"),
                              setting: str = "") -> plt.Figure:
    """Mean gradient norm over models and its variance over models per epoch, per n (paper Fig. 11); beside
    them, where the runs record it, the same without the output weight w_out (docs/study.md#s8)."""
    panels = (("grad_norm", "gradient norm", "mean norm", lambda v: np.nanmean(v, axis=-1), True),
              ("grad_norm_var", "variance over models", "variance", lambda v: v, True))
    if any(k.endswith(".grad_norm_body") for k in metrics):
        panels += (("grad_norm_body", "norm without w_out", "mean norm", panels[0][3], True),
                   ("grad_norm_body_var", "its variance over models", "variance", panels[1][3], True))
    return _supervised(metrics, families, panels, setting, "mean and variance over models")
