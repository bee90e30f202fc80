"""The paper's RL panels, drawn from stored results (no training here).

Every function takes results (objects with ``.config`` and ``.metrics``, as the
store returns them) and returns a matplotlib Figure with one column per
environment; :func:`save` writes it as PNG and PDF.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable

import matplotlib.pyplot as plt
import numpy as np

from .metrics import gradient_stats, return_stats, rolling_mean


def describe(result) -> str:
    """A short legend label for a DQN run: what distinguishes it within its figure."""
    tags = getattr(result, "tags", None)
    if not tags:
        m = result.config.model
        return f"{m.family} n={m.n_qubits}"
    parts = []
    for key, value in tags.items():
        short = key.split(".")[-1]
        if isinstance(value, bool):
            parts.append(f"{short.replace('_', ' ')} {'on' if value else 'off'}")
        elif short in ("family",):
            parts.append(str(value))
        elif short == "qubits":
            parts.append(f"n={value}")
        elif short == "target_every":
            parts.append(f"C={value}")
        else:
            parts.append(f"{short}={value}")
    return ", ".join(parts)


def by_env(results: Iterable) -> dict[str, list]:
    """Results grouped by environment id, in first-seen order."""
    out: dict[str, list] = {}
    for r in results:
        out.setdefault(r.config.env, []).append(r)
    return out


def _columns(groups: dict, rows: int = 1, height: float = 3.6):
    fig, axes = plt.subplots(rows, len(groups), figsize=(6.2 * len(groups), height * rows), squeeze=False)
    return fig, axes


def plot_returns(results, label: Callable = describe, window: int = 1) -> plt.Figure:
    """Mean return +- std over agents per episode (paper Fig. 4, 6, 8, 10 top)."""
    groups = by_env(results)
    fig, axes = _columns(groups)
    for ax, (env, runs) in zip(axes[0], groups.items()):
        for r in runs:
            mean, std = return_stats(r.metrics["returns"])
            mean, std = rolling_mean(mean, window), rolling_mean(std, window)
            x = np.arange(1, len(mean) + 1)
            (line,) = ax.plot(x, mean, lw=1.2, marker="o" if len(x) == 1 else None, label=label(r))
            ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.15, lw=0)
        ax.set(title=env, xlabel="episode", ylabel="return")
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def plot_gradients(results, label: Callable = describe, window: int = 100) -> plt.Figure:
    """Rolling mean over agents of the gradient norm (top) and its variance over agents (bottom),
    per training step, before the first agent solved (SPEC S5; paper Fig. 5, 6, 10 bottom)."""
    groups = by_env(results)
    fig, axes = _columns(groups, rows=2, height=3.2)
    for j, (env, runs) in enumerate(groups.items()):
        for r in runs:
            mean, var = gradient_stats(r.metrics["grad_norm_total"], window)
            axes[0, j].plot(mean, lw=1.1, label=label(r))
            axes[1, j].plot(var, lw=1.1, label=label(r))
        axes[0, j].set(title=env, ylabel="mean gradient norm")
        axes[1, j].set(xlabel="training step", ylabel="variance of the norm")
        for ax in axes[:, j]:
            if any(line.get_ydata().size and np.nanmin(line.get_ydata()) > 0 for line in ax.get_lines()):
                ax.set_yscale("log")
        axes[0, j].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def plot_loss(results, label: Callable = describe, window: int = 100) -> plt.Figure:
    """Mean loss over agents per training step, rolling mean (paper Fig. 7)."""
    groups = by_env(results)
    fig, axes = _columns(groups)
    for ax, (env, runs) in zip(axes[0], groups.items()):
        for r in runs:
            loss = r.metrics["loss"]
            if loss.size:
                ax.plot(rolling_mean(np.nanmean(loss, axis=0), window), lw=1.1, label=label(r))
        ax.set(title=env, xlabel="training step", ylabel="loss (MSE)", yscale="log")
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def save(fig: plt.Figure, folder: str | Path, name: str) -> list[Path]:
    """Write fig as <folder>/<name>.png and .pdf (written, then renamed into place)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for ext in ("png", "pdf"):
        final = folder / f"{name}.{ext}"
        tmp = folder / f".{name}.tmp.{ext}"
        fig.savefig(tmp, dpi=130, bbox_inches="tight")
        tmp.replace(final)
        paths.append(final)
    return paths


# --------------------------------------------------------------------------- Fig. 9, 11, 12


def plot_variance_scaling(curves: dict[str, dict]) -> plt.Figure:
    """Var over agents of the first-step gradient norm vs n, log scale, with the exponential and
    polynomial fits of each cost (paper Fig. 9). curves maps a cost name to barren_plateau.analyse()."""
    fig, ax = plt.subplots(figsize=(6.2, 4.2))
    for name, a in curves.items():
        q, var = np.asarray(a["qubits"], float), np.asarray(a["variance"], float)
        (line,) = ax.plot(q, var, "o-", lw=1.2, label=f"{name} cost")
        grid = np.linspace(q.min(), q.max(), 100)
        for kind, style, xs in (("exponential", "--", grid), ("polynomial", ":", np.log(grid))):
            fit = a.get(kind)
            if fit is not None:
                ax.plot(grid, np.exp(fit.slope * xs + fit.intercept), style, color=line.get_color(), lw=1,
                        label=f"{name} {kind} fit, R$^2$={fit.r2:.3f}")
    ax.set(yscale="log", xlabel="qubits n", ylabel="Var of the gradient norm", title="First training step, CartPole-v0")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _per_n(ax, metrics: dict, family: str, key: str, reduce=lambda v: np.nanmean(v, axis=-1)):
    qubits = np.asarray(metrics["qubits"])
    cmap = plt.get_cmap("viridis")
    for i, n in enumerate(qubits):
        values = reduce(metrics[f"{family}.{key}"][i])
        ax.plot(np.arange(1, len(values) + 1), values, color=cmap(i / max(1, len(qubits) - 1)), lw=1.2, label=f"n={n}")


def plot_supervised_performance(metrics: dict, families=("skolik_reuploading", "uqc_full")) -> plt.Figure:
    """Training accuracy, validation accuracy and training MSE per epoch, one line per n (Fig. 11)."""
    fams = [f for f in families if f"{f}.val_acc" in metrics]
    fig, axes = plt.subplots(len(fams), 3, figsize=(15, 3.4 * len(fams)), squeeze=False)
    for row, family in zip(axes, fams):
        for ax, (key, name) in zip(row, (("train_acc", "training accuracy"), ("val_acc", "validation accuracy"), ("mse", "MSE"))):
            _per_n(ax, metrics, family, key)
            ax.set(title=f"{family}: {name}", xlabel="epoch", ylabel=name)
        row[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_supervised_gradients(metrics: dict, families=("skolik_reuploading", "uqc_full")) -> plt.Figure:
    """Mean gradient norm over models and its variance over models per epoch, per n (Fig. 12)."""
    fams = [f for f in families if f"{f}.grad_norm" in metrics]
    fig, axes = plt.subplots(len(fams), 2, figsize=(11, 3.4 * len(fams)), squeeze=False)
    for row, family in zip(axes, fams):
        _per_n(row[0], metrics, family, "grad_norm")
        _per_n(row[1], metrics, family, "grad_norm_var", reduce=lambda v: v)
        row[0].set(title=f"{family}: gradient norm", xlabel="epoch", ylabel="mean norm", yscale="log")
        row[1].set(title=f"{family}: variance over models", xlabel="epoch", ylabel="variance", yscale="log")
        row[0].legend(fontsize=7)
    fig.tight_layout()
    return fig
