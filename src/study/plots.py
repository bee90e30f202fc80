"""The paper's RL and supervised panels, drawn from stored results (no training here).

Every RL function takes results (objects with ``.config``, ``.metrics`` and the
sweep ``.tags``) and returns a matplotlib Figure with one column per
environment; :func:`save` writes it as PNG and PDF. Figures follow the paper's
wording: legends in words (``Skolik re-uploading, input + output scaling``),
outside the data; where runs differ in two factors, line style tells the first
apart and colour the rest; every figure carries a footer with the profile, the
number of agents and what the shading or smoothing is.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from . import circuits
from .fileio import atomic_path
from .metrics import gradient_stats, loss_curve, return_stats, rolling_mean

STYLES = ("-", "--", ":", "-.")
CONTEXT: dict = {"profile": None, "overrides": "", "versus": ""}  # set by study.notebook.load, in every footer


def set_context(profile: str | None = None, overrides: str = "", versus: str = "") -> None:
    """What the footer of every figure drawn from now on names: the profile, the config overrides
    (``lr.variational=0.01``) and, for a comparison, what the grey dashed lines are."""
    CONTEXT.update(profile=profile, overrides=overrides, versus=versus)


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


def describe(result) -> str:
    """A legend label in the paper's words: what distinguishes a run within its figure."""
    tags = getattr(result, "tags", None)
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


def _factors(results) -> tuple[list, list]:
    """(style key, colour key) per run: the first varying tag sets the line style when two or more vary."""
    tags = [dict(getattr(r, "tags", None) or {}) for r in results]
    varying = [k for k in dict.fromkeys(k for t in tags for k in t) if len({repr(t.get(k)) for t in tags}) > 1]
    first, rest = (varying[0], varying[1:]) if len(varying) >= 2 else (None, varying)
    style = [repr(t.get(first)) if first else None for t in tags]
    return style, [tuple(t.get(k) for k in rest) for t in tags]


def _numeric(keys: list[tuple]) -> bool:
    """True when every colour key is one number (n, C): those get a sequential colour map."""
    def number(v) -> bool:
        try:
            return not isinstance(v, bool) and float(v) == float(v)
        except (TypeError, ValueError):
            return False
    return all(len(k) == 1 and number(k[0]) for k in keys)


def styles(results) -> list[dict]:
    """matplotlib line properties per run: colour per colour key, line style per style key."""
    style_keys, colour_keys = _factors(results)
    colours = list(dict.fromkeys(repr(c) for c in colour_keys))
    sequential = len(colours) > 1 and _numeric(colour_keys)
    cmap = plt.get_cmap("viridis")
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    style_of = {k: STYLES[i % len(STYLES)] for i, k in enumerate(dict.fromkeys(style_keys))}
    out = []
    for s, c in zip(style_keys, colour_keys):
        i = colours.index(repr(c))
        # viridis stops at 0.8: its yellow end is unreadable on white
        colour = cmap(0.8 * i / (len(colours) - 1)) if sequential else cycle[i % len(cycle)]
        out.append({"color": colour, "linestyle": style_of[s] if s is not None else "-"})
    return out


def _agents(results) -> str:
    counts = sorted({getattr(r.config, "agents", None) for r in results} - {None})
    return "/".join(map(str, counts)) or "?"


def footer(fig: plt.Figure, text: str) -> None:
    """A footer below the axes: profile and overrides, then ``text`` (agents, shading, smoothing), then what a
    comparison draws in grey on a second line."""
    profile, overrides, versus = (CONTEXT.get(k) for k in ("profile", "overrides", "versus"))
    line = "; ".join(x for x in (f"profile {profile}" if profile else "",
                                 f"overrides {overrides}" if overrides else "", text) if x)
    fig.text(0.01, 0.0, line + (f"\n{versus}" if versus else ""), ha="left", va="top", fontsize=7, color="0.35")


def _columns(groups: dict, rows: int = 1, height: float = 3.4):
    fig, axes = plt.subplots(rows, len(groups), figsize=(5.2 * len(groups) + 2.6, height * rows), squeeze=False,
                             layout="constrained")
    return fig, axes


def _legend(fig: plt.Figure, ax) -> None:
    """One legend for the figure, to the right of every axes (never over the curves)."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside right upper", fontsize=7, frameon=False)


def _integer_x(*axes) -> None:
    """Whole-number ticks on episode and step axes, also when a curve has a single point."""
    for ax in axes:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))


def plot_returns(results, label: Callable = describe, window: int = 1) -> plt.Figure:
    """Mean return +- std over agents per episode (paper Fig. 4, 6, 8, 10 top)."""
    groups = by_env(results)
    fig, axes = _columns(groups)
    for ax, (env, runs) in zip(axes[0], groups.items()):
        for r, st in zip(runs, styles(runs)):
            mean, std = return_stats(r.metrics["returns"])
            mean, std = rolling_mean(mean, window), rolling_mean(std, window)
            x = np.arange(1, len(mean) + 1)
            ax.plot(x, mean, lw=1.2, marker="o" if len(x) == 1 else None, label=label(r), **st)
            ax.fill_between(x, mean - std, mean + std, color=st["color"], alpha=0.12, lw=0)
        ax.set(title=env, xlabel="episode", ylabel="return")
        _integer_x(ax)
    _legend(fig, axes[0, 0])
    smooth = f", rolling mean over {window} episodes" if window > 1 else ""
    footer(fig, f"{_agents(results)} agents per line; line: mean over agents, shading: ± 1 std over agents{smooth}")
    return fig


def plot_gradients(results, label: Callable = describe, window: int = 100) -> plt.Figure:
    """Rolling mean over agents of the gradient norm (top) and its variance over agents (bottom),
    per training step, before the first agent solved (docs/study.md#s5; paper Fig. 5, 6, 10 bottom)."""
    groups = by_env(results)
    fig, axes = _columns(groups, rows=2, height=3.0)
    for j, (env, runs) in enumerate(groups.items()):
        for r, st in zip(runs, styles(runs)):
            mean, var = gradient_stats(r.metrics, window)
            axes[0, j].plot(np.arange(1, len(mean) + 1), mean, lw=1.1, label=label(r), **st)
            axes[1, j].plot(np.arange(1, len(var) + 1), var, lw=1.1, label=label(r), **st)
        axes[0, j].set(title=env, ylabel="mean gradient norm")
        axes[1, j].set(xlabel="training step", ylabel="variance of the norm")
        for ax in axes[:, j]:
            if any(line.get_ydata().size and np.nanmin(line.get_ydata()) > 0 for line in ax.get_lines()):
                ax.set_yscale("log")
            _integer_x(ax)
    _legend(fig, axes[0, 0])
    footer(fig, f"{_agents(results)} agents per line; mean and variance over agents, rolling mean over {window} "
                "training steps, up to the step where the first agent stopped training (no shading)")
    return fig


def plot_loss(results, label: Callable = describe, window: int = 100) -> plt.Figure:
    """Mean loss over agents per training step, rolling mean (paper Fig. 7)."""
    groups = by_env(results)
    fig, axes = _columns(groups)
    for ax, (env, runs) in zip(axes[0], groups.items()):
        for r, st in zip(runs, styles(runs)):
            loss = loss_curve(r.metrics, window)
            if loss.size:
                ax.plot(np.arange(1, len(loss) + 1), loss, lw=1.1, label=label(r), **st)
        ax.set(title=env, xlabel="training step", ylabel="loss (MSE)", yscale="log")
        _integer_x(ax)
    _legend(fig, axes[0, 0])
    footer(fig, f"{_agents(results)} agents per line; mean over agents, rolling mean over {window} training steps "
                "(no shading)")
    return fig


def save(fig: plt.Figure, folder: str | Path, name: str) -> list[Path]:
    """Write fig as <folder>/<name>.png and .pdf (written, then renamed into place); closes nothing."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        final = folder / f"{name}.{ext}"
        with atomic_path(final) as tmp:
            fig.savefig(tmp, dpi=130, bbox_inches="tight", format=ext)
        paths.append(final)
    return paths


# --------------------------------------------------------------------------- Fig. 9, 11, 12


def plot_variance_scaling(curves: dict[str, dict], samples: int | None = None) -> plt.Figure:
    """Var over agents of the first-step gradient norm vs n, log scale, with the exponential and
    polynomial fits of each cost (paper Fig. 9). curves maps a cost name to barren_plateau.analyse()."""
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
    _legend(fig, ax)
    what = f"{samples} uniformly sampled parameter sets per n" if samples else "variance over sampled parameter sets"
    footer(fig, f"{what}; dashed: exponential fit, dotted: polynomial fit")
    return fig


def _per_n(ax, metrics: dict, family: str, key: str, reduce=lambda v: np.nanmean(v, axis=-1)):
    qubits = np.asarray(metrics["qubits"])
    cmap = plt.get_cmap("viridis")
    for i, n in enumerate(qubits):
        values = reduce(metrics[f"{family}.{key}"][i])
        colour = cmap(0.8 * i / max(1, len(qubits) - 1))  # no yellow: viridis stops at 0.8
        ax.plot(np.arange(1, len(values) + 1), values, color=colour, lw=1.2, label=f"n = {n}")
    _integer_x(ax)


def _models(metrics: dict, family: str) -> str:
    for key in (f"{family}.train_acc", f"{family}.grad_norm"):
        if key in metrics and np.ndim(metrics[key]) == 3:
            return str(np.shape(metrics[key])[-1])
    return "?"


def plot_supervised_performance(metrics: dict, families=("skolik_reuploading", "uqc_full")) -> plt.Figure:
    """Training accuracy, validation accuracy and training MSE per epoch, one line per n (Fig. 11)."""
    fams = [f for f in families if f"{f}.val_acc" in metrics]
    fig, axes = plt.subplots(len(fams), 3, figsize=(15, 3.2 * len(fams)), squeeze=False, layout="constrained")
    for row, family in zip(axes, fams):
        for ax, (key, name) in zip(row, (("train_acc", "training accuracy"), ("val_acc", "validation accuracy"),
                                         ("mse", "MSE"))):
            _per_n(ax, metrics, family, key)
            ax.set(title=f"{family_name(family)}: {name}", xlabel="epoch", ylabel=name)
    if fams:
        _legend(fig, axes[0, 0])
    models = "/".join(dict.fromkeys(_models(metrics, f) for f in fams))
    footer(fig, f"{models} models per line; mean over models (no shading)")
    return fig


def plot_supervised_gradients(metrics: dict, families=("skolik_reuploading", "uqc_full")) -> plt.Figure:
    """Mean gradient norm over models and its variance over models per epoch, per n (Fig. 12)."""
    fams = [f for f in families if f"{f}.grad_norm" in metrics]
    fig, axes = plt.subplots(len(fams), 2, figsize=(11, 3.2 * len(fams)), squeeze=False, layout="constrained")
    for row, family in zip(axes, fams):
        _per_n(row[0], metrics, family, "grad_norm")
        _per_n(row[1], metrics, family, "grad_norm_var", reduce=lambda v: v)
        row[0].set(title=f"{family_name(family)}: gradient norm", xlabel="epoch", ylabel="mean norm", yscale="log")
        row[1].set(title=f"{family_name(family)}: variance over models", xlabel="epoch", ylabel="variance",
                   yscale="log")
    if fams:
        _legend(fig, axes[0, 0])
    models = "/".join(dict.fromkeys(_models(metrics, f) for f in fams))
    footer(fig, f"{models} models per line; mean and variance over models (no shading)")
    return fig
