"""Check the committed reference on this machine (`make verify`, docs/store.md#one-configuration-one-result).

For a sample of reference runs, at least one per notebook and run kind, retrain the beginning of the
run (the first ``episodes`` DQN episodes, the first qubit counts and agents of a barren-plateau run,
the first epochs of the smallest supervised models) and compare it with the committed digest:

- bit for bit when this machine computes as the reference did (same torch, numpy, gymnasium and CPU
  as the digest records). The first K episodes of a DQN run do not depend on its total episodes, so
  returns, lengths and epsilon are compared exactly; per-step series, which a digest keeps as block
  means of 20 steps, are compared exactly over the complete blocks inside the retrained steps (the
  last, partial block is skipped);
- statistically otherwise (another torch, BLAS or CPU may round differently, and a DQN amplifies one
  rounding difference into another trajectory): a two-sided Mann-Whitney test over agents of a
  per-agent summary (mean return over the retrained episodes; gradient norm; final accuracy), which
  passes at p >= ALPHA.

With overrides (``make verify SET="arithmetic=fast"``) the runs are retrained with them on top of the digest's
config, another computation than the reference's: they are compared statistically whatever the machine.

A digest whose config does not hash to its name or whose file is not its recorded size is damaged
or foreign: verify says so and fails; so does a folder any of whose digests is not the one its manifest
records (every byte, not only the episodes retrained).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .base.config import ConfigError, from_dict, to_dict
from .pipeline.overrides import deep_merge, dotted
from .records import digest
from .records.kinds import config_class
from .records.store import environment_meta, machine
from .trainers import barren_plateau, supervised
from .trainers.dqn import train

DEFAULT_EPISODES = 100  # 3.5 min for the whole sample on the idle 2-core machine (30 episodes: 32 s)
ALPHA = 0.01  # a statistical comparison fails below this p-value
COMPARED_VERSIONS = ("torch", "numpy", "gymnasium")
# One run per notebook and run kind, as the reference laid them out (reports/paper/run_info.md).
SAMPLE = (
    ("target_period", "aadf06a6f00c31ae"),  # dqn, trained in a pack with C = 500, 1000, 2500
    ("scaling_ablation", "5a7da27506b55e30"),  # dqn, in a pack with other trainable groups
    ("entanglement", "a84946f75610b441"),  # dqn, in a pack with the CZ ring on and off
    ("qubit_scaling", "6817398f1b081b62"),  # dqn, trained as agent shards
    ("barren_plateau", "4e4143a14f3c7147"),  # barren_plateau
    ("supervised", "93e8e55e42bb1d54"),  # supervised
)
BARREN_QUBITS, BARREN_AGENTS, SUPERVISED_EPOCHS = 3, 32, 5  # the slices retrained of the other kinds


@dataclass
class Check:
    """The verdict on one reference run."""

    notebook: str
    key: str
    ok: bool
    line: str


def same_machine(meta: dict) -> list[str]:
    """Why this machine may compute other bits than the one that made a digest's run (empty: none)."""
    here, why = environment_meta(), []
    for name in COMPARED_VERSIONS:
        a, b = meta.get("versions", {}).get(name), here["versions"].get(name)
        if a != b:
            why.append(f"{name} {a} there, {b} here")
    recorded = meta.get("machine")
    if recorded is None:
        if meta.get("platform") != here["platform"]:
            why.append(f"CPU not recorded; platform {meta.get('platform')} there, {here['platform']} here")
    else:
        mine = machine()
        why += [f"{k} {recorded.get(k)} there, {mine[k]} here" for k in mine if recorded.get(k) != mine[k]]
    return why


def load_reference(folder: Path, key: str) -> tuple[dict, dict[str, np.ndarray]]:
    """The sidecar and arrays of one digest, checked: its config hashes to its name, its file has its size."""
    info = json.loads((folder / f"{key}.json").read_text())
    config = info["config"]
    kind = info["kind"]
    typed = from_dict(config_class(kind), config, "config")
    if digest.match_key(kind, typed) != key:
        raise digest.DigestError(f"{key}.json: its config hashes to {digest.match_key(kind, typed)}, not {key}")
    index = folder / digest.INDEX_FILE
    size = json.loads(index.read_text())["runs"].get(key, {}).get("bytes") if index.is_file() else None
    path = folder / f"{key}.npz"
    if size is not None and path.stat().st_size != size:
        raise digest.DigestError(f"{key}.npz: {path.stat().st_size} bytes, index.json records {size}")
    try:
        arrays = digest.load(path)
    except (OSError, ValueError) as e:
        raise digest.DigestError(f"{key}.npz: unreadable ({e})") from None
    return {**info, "typed": typed}, arrays


def first_difference(a: np.ndarray, b: np.ndarray) -> int | None:
    """Index along the last axis of the first column where a and b differ (NaN equals NaN), or None."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return 0
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    bad = np.nonzero(~same.reshape(-1, same.shape[-1]).all(0))[0]
    return int(bad[0]) if len(bad) else None


def mann_whitney(x: np.ndarray, y: np.ndarray) -> float:
    """Two-sided Mann-Whitney p-value of two samples (1.0 when both are identical constants)."""
    from scipy.stats import mannwhitneyu  # scipy loads only for a statistical comparison

    x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
    if np.array_equal(x, y):
        return 1.0
    return float(mannwhitneyu(x, y, alternative="two-sided").pvalue)


# --------------------------------------------------------------------------- per kind


def _dqn(config, ref: dict[str, np.ndarray], episodes: int):
    """Retrain the first episodes; (first differing episode per metric, per-agent summaries here and there, unit)."""
    K = min(episodes, config.dqn.episodes)
    got = train(replace(config, dqn=replace(config.dqn, episodes=K)))
    diffs = {k: first_difference(got[k], ref[k][:, :K]) for k in ("returns", "lengths", "epsilon")}
    mine = digest.make(got)
    complete = int(np.min(mine["train_steps"])) // digest.STEP_STRIDE
    ends = np.cumsum(got["lengths"], axis=1)  # environment steps at the end of each episode
    for key in ("loss", "grad_norm_total"):
        a, b = mine[key][:, :complete], ref[key][:, :complete]
        bad = [(k, int(np.nonzero(a[k] != b[k])[0][0])) for k in range(len(a)) if not np.array_equal(a[k], b[k])]
        # the episode of the first step of the first differing block of 20 training steps
        steps = [got["train_env_step"][k, block * digest.STEP_STRIDE] for k, block in bad]
        diffs[key] = min((int(np.searchsorted(ends[k], s)) for (k, _), s in zip(bad, steps)), default=None)
    return diffs, (np.nanmean(got["returns"], 1), np.nanmean(ref["returns"][:, :K], 1)), "episode"


def _barren(config, ref: dict[str, np.ndarray], episodes: int):
    q, a = min(BARREN_QUBITS, len(config.qubits)), min(BARREN_AGENTS, config.agents)
    got = barren_plateau.execute(replace(config, qubits=tuple(config.qubits[:q]), agents=a))
    diffs = {k: first_difference(got[k], ref[k][:q, :a]) for k in ("grad_norm", "loss")}
    return diffs, (got["grad_norm"][-1], ref["grad_norm"][q - 1, :a]), "agent"


def _supervised(config, ref: dict[str, np.ndarray], episodes: int):
    e = min(SUPERVISED_EPOCHS, config.epochs)
    got = supervised.execute(replace(config, qubits=tuple(config.qubits[:1]), epochs=e))
    family = config.families[0]
    keys = [f"{family}.{m}" for m in ("train_acc", "val_acc", "mse")]
    diffs = {k: first_difference(got[k][0].T, ref[k][0, :e].T) for k in keys}
    last = f"{family}.val_mse"
    return diffs, (got[last][0, -1], ref[last][0, e - 1]), "epoch"


RETRAIN: dict[str, Callable] = {"dqn": _dqn, "barren_plateau": _barren, "supervised": _supervised}


def overridden(kind: str, typed, overrides: dict[str, Any]):
    """The digest's config with dotted ``overrides`` on top (ConfigError naming a bad key or value)."""
    plain = to_dict(typed)
    for k, v in overrides.items():
        plain = deep_merge(plain, dotted(k, v))
    return from_dict(config_class(kind), plain, "config")


def check(folder: Path, notebook: str, key: str, episodes: int = DEFAULT_EPISODES,
          overrides: dict[str, Any] | None = None) -> Check:
    """Retrain one reference run's beginning (with ``overrides`` on top of its config) and compare it with its
    digest."""
    try:
        info, ref = load_reference(folder, key)
    except (OSError, KeyError, ValueError, digest.DigestError) as e:
        return Check(notebook, key, False, f"{notebook} {key}: damaged or foreign reference: {e}")
    config = info["typed"]
    if overrides:
        try:
            config = overridden(info["kind"], config, overrides)
        except ConfigError as e:
            return Check(notebook, key, False, f"{notebook} {key}: {e}")
    diffs, (here, there), unit = RETRAIN[info["kind"]](config, ref, episodes)
    first = min((d for d in diffs.values() if d is not None), default=None)
    label = f"{notebook} {key} ({info['kind']})"
    if first is None:
        return Check(notebook, key, True, f"{label}: matches")
    where = f"differs from {unit} {first + 1} ({', '.join(k for k, d in diffs.items() if d is not None)})"
    why = same_machine(info.get("meta", {}))
    if config != info["typed"]:
        why.insert(0, "retrained with " + " ".join(f"{k}={v}" for k, v in overrides.items()))
    if not why:
        return Check(notebook, key, False, f"{label}: {where}, on a machine that computes as the reference's did")
    p = mann_whitney(here, there)
    verdict = "statistically equivalent" if p >= ALPHA else "NOT equivalent"
    other = "another computation" if config != info["typed"] else "another machine"
    return Check(notebook, key, p >= ALPHA, f"{label}: {where}; {other} ({'; '.join(why)}): "
                 f"{verdict}, Mann-Whitney over {len(here)} agents p = {p:.3g} (fails below {ALPHA})")


def verify(folder: str | Path, runs: tuple[tuple[str, str], ...] = SAMPLE, episodes: int = DEFAULT_EPISODES,
           echo: Callable[[str], Any] = print, overrides: dict[str, Any] | None = None) -> bool:
    """Check every run of ``runs`` against the digests in ``folder``, one line each; True if all pass. A folder
    whose digests are not as its manifest records (docs/store.md#the-reference) fails in one line, unretrained.
    ``overrides``: dotted config keys set on every retrained run (then compared statistically)."""
    try:
        digest.check_signed(folder, claims=False)
    except digest.DigestError as e:
        echo(f"verify: {e}")
        return False
    ok = True
    for notebook, key in runs:
        result = check(Path(folder), notebook, key, episodes, overrides)
        echo(result.line)
        ok &= result.ok
    return ok
