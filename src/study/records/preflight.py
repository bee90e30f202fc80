"""Checks made before any training starts, so that a sweep fails in one line instead of after compute.

The results folder must be writable, every run's device present, a Dask scheduler address
parseable and answering as a Dask scheduler within STUDY_DASK_TIMEOUT, and every run's memory
estimate (state vectors with their autograd graph, the batch, the replay buffer, the per-episode
and per-step arrays) must fit in the memory available to this process: the machine's, or less
under the process's own cgroup limit.
"""
from __future__ import annotations

import asyncio
import contextlib
import math
import os
import socket
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any, Iterable

from ..base.config import ConfigError, env_seconds
from ..base.errors import one_line
from .devices import available_device
from .kinds import kind as run_kind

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


STORE_DIRS = (".locks", ".partial", ".partial/packs", ".quarantine")  # the store's own folders, never links


def check_folders(root: str | os.PathLike, kinds: Iterable[str]) -> None:
    """Fail before any compute where a folder the store writes into is a file, or one of its own folders a
    symbolic link (docs/store.md#what-the-store-guarantees): the results would be computed, then lost."""
    root = Path(root)
    for name in [*sorted(set(kinds)), *STORE_DIRS]:
        path = root / name
        own = name.startswith(".")
        if own and path.is_symlink():
            raise PreflightError(f"{path}: a symbolic link, never followed; remove it (the store makes the folder)")
        if os.path.lexists(path) and not path.is_dir():
            raise PreflightError(f"{path}: not a folder, and the store writes runs there; move it away")


def check_device(device: str) -> None:
    """A cuda / mps device must exist here (the config check only validates the name)."""
    if device.split(":")[0] == "cpu":
        return
    dev = available_device(device)  # ConfigError in one line where CUDA / MPS is missing
    import torch  # 3.7 s for a bare import of study.records.preflight (a kind's module loads it anyway)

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
    return env_seconds(DASK_TIMEOUT_ENV, DASK_TIMEOUT_S, "how long to wait for a Dask scheduler and its workers")


def _identity(address: str, timeout_s: float) -> Any:
    """What the Dask server at ``address`` says to an identity call, None if it gave no Dask reply within
    ``timeout_s``: distributed.Client itself waits far past its timeout on an endpoint that accepts TCP but
    is not a scheduler. Runs in its own thread and event loop, so that it works inside Jupyter too."""
    from distributed.comm import connect  # 1.6 s: only where a Dask scheduler is named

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


def complex_bytes(precision: str) -> int:
    """Bytes of one complex amplitude."""
    return 16 if precision == "complex128" else 8


def graph_states(n_layers: int) -> int:
    """State vectors an L-layer circuit keeps per batch row for its backward pass (read as +-50%)."""
    return GRAPH_STATES_PER_LAYER * n_layers + 2


def memory_estimate(kind: str, config: Any) -> dict[str, float]:
    """Bytes per part of one run, as its kind estimates them ({} where it cannot say)."""
    return dict(run_kind(kind).memory_bytes(config))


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
        import torch  # 3.7 s for a bare import of study.records.preflight (a kind's module loads it anyway)

        index = int(device.split(":")[1]) if ":" in device else 0
        return float(torch.cuda.mem_get_info(index)[0])
    free = None
    with contextlib.suppress(OSError, ValueError, StopIteration):
        lines = Path("/proc/meminfo").read_text().splitlines()
        free = float(next(ln for ln in lines if ln.startswith("MemAvailable:")).split()[1]) * 1024
    if free is None:
        with contextlib.suppress(ValueError, OSError, AttributeError):
            free = float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    known = [x for x in (free, _cgroup_free(), _dask_worker_free()) if x is not None]
    return min(known) if known else None


def _dask_worker_free() -> float | None:
    """Inside a Dask worker with a memory limit: the limit less what the worker process holds now (the nanny
    kills a worker past it, whatever the machine has free); None elsewhere."""
    distributed = sys.modules.get("distributed")  # a Dask worker has it loaded; nothing else needs it
    if distributed is None:
        return None
    try:
        worker = distributed.get_worker()
    except ValueError:  # not inside a worker's task
        return None
    limit = getattr(getattr(worker, "memory_manager", None), "memory_limit", None)
    if not limit:
        return None
    import psutil  # a dependency of distributed

    return float(limit - psutil.Process().memory_info().rss)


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


def check_worker(kind: str, config: Any, label: str = "") -> None:
    """The device and memory checks of one run, where it is about to run (a Dask worker)."""
    if run_kind(kind).uses_device:
        check_device(str(getattr(config, "device", "cpu")))
    check_memory(kind, config, label)


def check_runs(specs: Iterable[Any], root: str | os.PathLike, scheduler: Any = None) -> None:
    """Every check above for the runs about to be computed (devices and memory are the workers'
    own business on a Dask cluster)."""
    specs = list(specs)
    if scheduler is not None:
        check_scheduler(scheduler)
    else:
        for device in sorted({str(getattr(s.config, "device", "cpu")) for s in specs if run_kind(s.kind).uses_device}):
            check_device(device)
        for s in specs:
            check_memory(s.kind, s.config, s.label)
    check_writable(root)  # it creates the folder
    kinds = [k for s in specs for k in (s.kind, run_kind(s.kind).pack_kind, run_kind(s.kind).shard_kind) if k]
    check_folders(root, kinds)
