"""Checks made before any training starts, so that a sweep fails in one line instead of after compute.

The results folder must be writable, every run's device present, a Dask scheduler address
parseable and answering as a Dask scheduler within STUDY_DASK_TIMEOUT, and every run's memory
estimate (state vectors with their autograd graph, the batch, the replay buffer, the per-episode
and per-step arrays) must fit in the memory available to this process: the machine's, or less
under the process's own cgroup limit.
"""
from __future__ import annotations

import contextlib
import importlib
import math
import os
import socket
import tempfile
import threading
from pathlib import Path
from typing import Any, Callable, Iterable

from .config import ConfigError
from .errors import one_line

# State vectors the autograd graph keeps per layer and batch row: measured on the barren-plateau
# study (about 36 MB per agent at n = 16, L = 5, complex64), so read the estimate as +-50%.
GRAPH_STATES_PER_LAYER = 14


class PreflightError(ConfigError):
    """This machine cannot run what was asked (folder, device, scheduler or memory)."""


BYTE_UNITS = ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB", "ZiB", "YiB")


def fmt_bytes(n: float | None) -> str:
    """1.5 KiB, 3.0 GiB, 8.0 TiB; past 1024 YiB a power of ten ('1.2e+301 B'); '?' when unknown.

    Estimates are Python integers where state vectors of many qubits would overflow a float.
    """
    if n is None:
        return "?"
    if abs(n) >= 1024 ** len(BYTE_UNITS):
        exponent = int(math.log10(abs(n)))
        return f"{n / 10**exponent:.1f}e+{exponent} B" if isinstance(n, int) else f"{n:.1e} B"
    for i, unit in enumerate(BYTE_UNITS):
        if abs(n) < 1024 ** (i + 1) or unit == BYTE_UNITS[-1]:
            return f"{n:.0f} {unit}" if i == 0 else f"{n / 1024**i:.1f} {unit}"
    return "?"


# --------------------------------------------------------------------------- folder, device, scheduler


def check_writable(root: str | os.PathLike) -> None:
    """Create the results folder and a probe file in it; fail naming the folder and the cause."""
    root = Path(root)
    try:
        root.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".probe-", dir=root)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise PreflightError(f"results folder {str(root)!r} is not writable ({one_line(e)}); "
                             f"choose another with --results") from None


def check_device(device: str) -> None:
    """A cuda / mps device must exist here (the config check only validates the name)."""
    if device.split(":")[0] == "cpu":
        return
    from .runs import available_device

    dev = available_device(device)  # ConfigError in one line where CUDA / MPS is missing
    import torch

    if dev.type == "cuda" and (dev.index or 0) >= torch.cuda.device_count():
        raise PreflightError(f"device={device!r}: this machine has {torch.cuda.device_count()} CUDA devices")


DASK_SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")  # the address schemes distributed knows


def parse_scheduler(address: Any) -> tuple[str, int] | None:
    """(host, port) of a ``tcp://HOST:PORT`` or ``HOST:PORT`` address; None for a Client or other scheme."""
    if not isinstance(address, str):
        return None
    text = address.strip()
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    if scheme not in DASK_SCHEMES:
        raise PreflightError(f"scheduler {address!r}: unknown scheme {scheme!r}; expected tcp://HOST:PORT")
    if scheme not in ("tcp", "tls"):
        return None
    host, sep, port = rest.rstrip("/").rpartition(":")
    if not sep or not host.strip("[]"):
        raise PreflightError(f"scheduler {address!r}: expected tcp://HOST:PORT")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise PreflightError(f"scheduler {address!r}: port {port!r} is not a number in 1..65535")
    return host.strip("[]"), int(port)


DASK_TIMEOUT_ENV, DASK_TIMEOUT_S = "STUDY_DASK_TIMEOUT", 30.0


def dask_timeout() -> float:
    """Seconds a Dask scheduler has to answer, and to have a worker: STUDY_DASK_TIMEOUT, else DASK_TIMEOUT_S."""
    from .config import env_seconds

    return env_seconds(DASK_TIMEOUT_ENV, DASK_TIMEOUT_S, "how long to wait for a Dask scheduler and its workers")


def _identity(address: str, timeout_s: float) -> Any:
    """What the Dask server at ``address`` says to an identity call, None if it gave no Dask reply within
    ``timeout_s``: distributed.Client itself waits far past its timeout on an endpoint that accepts TCP but
    is not a scheduler. Runs in its own thread and event loop, so that it works inside Jupyter too."""
    import asyncio

    from distributed.comm import connect

    async def ask():
        comm = await connect(address, timeout=timeout_s)
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    reply: list[Any] = []

    def probe():
        with contextlib.suppress(Exception):
            reply.append(asyncio.run(asyncio.wait_for(ask(), timeout_s)))

    thread = threading.Thread(target=probe, daemon=True, name="dask-handshake")
    thread.start()
    thread.join(timeout_s + 1)
    return reply[0] if reply else None


def check_scheduler(address: Any, timeout_s: float | None = None) -> None:
    """The scheduler address parses, something listens there, and it answers as a Dask scheduler, all within
    ``timeout_s`` (default :func:`dask_timeout`)."""
    timeout_s = dask_timeout() if timeout_s is None else timeout_s
    hp = parse_scheduler(address)
    if hp is None:
        return
    try:
        with socket.create_connection(hp, timeout=timeout_s):
            pass
    except OSError as e:
        raise PreflightError(f"scheduler {address!r}: cannot reach {hp[0]}:{hp[1]} ({one_line(e)})") from None
    if address.strip().startswith("tls://"):  # the handshake needs the cluster's certificates: distributed's job
        return
    reply = _identity(f"tcp://{hp[0]}:{hp[1]}", timeout_s)
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        what = f"a Dask {kind}" if isinstance(kind, str) else f"no Dask reply within {timeout_s:g} s"
        raise PreflightError(f"scheduler {address!r}: {hp[0]}:{hp[1]} accepts connections but is not a Dask "
                             f"scheduler ({what}; a dashboard's port, 8787, is not the scheduler's, 8786)")


# --------------------------------------------------------------------------- memory


def _complex_bytes(precision: str) -> int:
    return 16 if precision == "complex128" else 8


def _graph(n_layers: int) -> int:
    return GRAPH_STATES_PER_LAYER * n_layers + 2


SERIES_BYTES_PER_STEP = 6 * 8 * 2 + 8  # loss, train_env_step, 4 gradient norms (float64), doubling capacity


def _dqn_memory(cfg: Any) -> dict[str, int]:
    """Every array of a run that grows with its size: state vectors and autograd graph, batch, replay buffer,
    the (agents, episodes) records and the per-training-step series (study.dqn.Lockstep)."""
    from .envs import env_spec

    m, hp = cfg.model, cfg.dqn
    c, dim, A, B = _complex_bytes(m.precision), 2 ** m.n_qubits, cfg.agents, hp.batch_size
    row = (2 * m.input_dim + 2) * c // 2 + 8  # s, s', r, done in real precision, a as int64
    # Upper bound of the training steps: every episode at the time limit. A growing series doubles its
    # capacity, and while it grows holds the old copy too (about one series' worth more).
    steps = hp.episodes * env_spec(cfg.env).max_steps // hp.update_every
    return {"state vectors": A * (B * (_graph(m.n_layers) + 2) + 1) * dim * c,
            "batch": A * B * row, "replay buffer": A * hp.buffer_size * row,
            "per-episode arrays": A * hp.episodes * 3 * 8,  # returns, lengths, epsilons
            "per-step arrays": A * steps * SERIES_BYTES_PER_STEP}


def _dqn_pack_memory(cfg: Any) -> dict[str, int]:
    """A pack trains its members as one stack: their parts add up."""
    total: dict[str, int] = {}
    for member in cfg.members:
        for k, v in _dqn_memory(member).items():
            total[k] = total.get(k, 0) + v
    return total


def _barren_plateau_memory(cfg: Any) -> dict[str, float]:
    rows = 1 if cfg.dedupe else cfg.batch_size
    chunk = min(cfg.chunk, cfg.agents)
    dim = 2 ** max(cfg.qubits)
    return {"state vectors": chunk * rows * (_graph(cfg.n_layers) + 2) * dim * _complex_bytes(cfg.precision)}


def _supervised_memory(cfg: Any) -> dict[str, float]:
    dim, c = 2 ** max(cfg.qubits), _complex_bytes(cfg.precision)
    train = cfg.models * cfg.batch_size * _graph(cfg.n_layers) * dim * c
    evaluate = cfg.models * 32 * 2 * dim * c  # no-grad evaluation in chunks of 32 samples
    return {"state vectors": max(train, evaluate), "data": cfg.n_samples * max(cfg.qubits) * 8}


ESTIMATORS: dict[str, Callable[[Any], dict[str, int]]] = {
    "dqn": _dqn_memory, "dqn_shard": _dqn_memory, "dqn_pack": _dqn_pack_memory,
    "barren_plateau": _barren_plateau_memory, "supervised": _supervised_memory,
}


def memory_estimate(kind: str, config: Any) -> dict[str, float]:
    """Bytes per part of one run ({} if the kind has no estimate); a kind module may define
    ``memory_bytes(config) -> dict`` instead of an entry in ESTIMATORS."""
    fn = ESTIMATORS.get(kind) or getattr(_kind_module(kind), "memory_bytes", None)
    return dict(fn(config)) if fn is not None else {}


PROC_ROOT, CGROUP_ROOT = Path("/proc"), Path("/sys/fs/cgroup")  # where the kernel shows them (tests: elsewhere)
_V2_FILES, _V1_FILES = ("memory.max", "memory.current"), ("memory.limit_in_bytes", "memory.usage_in_bytes")


def _own_cgroups() -> list[tuple[Path, tuple[str, str]]]:
    """(folder, (limit file, usage file)) of this process's memory cgroup, v2 and v1, from /proc/self/cgroup:
    a batch scheduler or container limits the process's own group (or a parent), not the root."""
    out = []
    with contextlib.suppress(OSError):
        for line in (PROC_ROOT / "self" / "cgroup").read_text().splitlines():
            _, controllers, path = (line.split(":", 2) + ["", ""])[:3]
            rel = path.strip().lstrip("/")
            if not controllers:  # v2 (unified), mounted at the root or, on hybrid systems, at unified/
                out += [(CGROUP_ROOT / rel, _V2_FILES), (CGROUP_ROOT / "unified" / rel, _V2_FILES)]
            elif "memory" in controllers.split(","):
                out.append((CGROUP_ROOT / "memory" / rel, _V1_FILES))
    return out


def _cgroup_free() -> float | None:
    """Bytes left under the tightest memory limit of this process's cgroup and its parents (v2 or v1),
    None without a limit. A group not visible here (another cgroup namespace) is skipped."""
    free = []
    for leaf, (limit_file, usage_file) in _own_cgroups():
        for folder in (leaf, *leaf.parents):
            if not folder.is_relative_to(CGROUP_ROOT):
                break
            with contextlib.suppress(OSError, ValueError):
                text = (folder / limit_file).read_text().strip()
                if text != "max" and int(text) < 1 << 60:  # v1 writes "no limit" as about 2**63
                    free.append(float(int(text) - int((folder / usage_file).read_text().strip())))
    return min(free, default=None)


def available_memory(device: str = "cpu") -> float | None:
    """Bytes free for a run on this machine: MemAvailable (and the cgroup limit), or the GPU's free memory."""
    if device.startswith("cuda"):
        import torch

        index = int(device.split(":")[1]) if ":" in device else 0
        return float(torch.cuda.mem_get_info(index)[0])
    free = None
    with contextlib.suppress(OSError, ValueError, StopIteration):
        lines = Path("/proc/meminfo").read_text().splitlines()
        free = float(next(ln for ln in lines if ln.startswith("MemAvailable:")).split()[1]) * 1024
    if free is None:
        with contextlib.suppress(ValueError, OSError, AttributeError):
            free = float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    known = [x for x in (free, _cgroup_free()) if x is not None]
    return min(known) if known else None


def memory_line(parts: dict[str, float]) -> str:
    """'8.0 TiB (state vectors 8.0 TiB, replay buffer 1.2 MiB)'."""
    detail = ", ".join(f"{k} {fmt_bytes(v)}" for k, v in parts.items())
    return f"{fmt_bytes(sum(parts.values()))} ({detail})"


def check_memory(kind: str, config: Any, label: str = "") -> None:
    """Fail when a run's estimated memory exceeds what its device has free."""
    parts = memory_estimate(kind, config)
    device = getattr(config, "device", "cpu")
    free = available_memory(device) if parts else None
    if free is not None and sum(parts.values()) > free:
        raise PreflightError(f"{'run ' + label + ': ' if label else ''}needs about {memory_line(parts)} "
                             f"but {fmt_bytes(free)} of {device} memory is available; "
                             f"lower the qubits, agents, episodes, batch or buffer size")


def _kind_module(kind: str) -> Any:
    from .runs import KINDS

    entry = KINDS.get(kind)
    try:
        return importlib.import_module(entry.module) if entry else None
    except ImportError:
        return None


def _ignores_device(kind: str) -> bool:
    """A kind whose module sets IGNORES_DEVICE = True computes on the CPU whatever its config says."""
    return bool(getattr(_kind_module(kind), "IGNORES_DEVICE", False))


def check_worker(kind: str, config: Any, label: str = "") -> None:
    """The device and memory checks of one run, where it is about to run (a Dask worker)."""
    if not _ignores_device(kind):
        check_device(str(getattr(config, "device", "cpu")))
    check_memory(kind, config, label)


def check_runs(specs: Iterable[Any], root: str | os.PathLike, scheduler: Any = None) -> None:
    """Every check above for the runs about to be computed (devices and memory are the workers'
    own business on a Dask cluster)."""
    if scheduler is not None:
        check_scheduler(scheduler)
    else:
        specs = list(specs)
        for device in sorted({str(getattr(s.config, "device", "cpu")) for s in specs if not _ignores_device(s.kind)}):
            check_device(device)
        for s in specs:
            check_memory(s.kind, s.config, s.label)
    check_writable(root)  # last: it creates the folder
