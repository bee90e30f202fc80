"""Wall-time calibration shared by every run kind: timed repeats, a busy-machine check, error bands.

A kind's ``estimate_seconds`` times a short piece of its own loop with :func:`time_call` (cached
per process with :func:`cached`) and returns an :class:`Estimate`: a float of seconds that also
carries an error band and, where the machine looked busy while timing, a note saying so. The band
is the model's own error (``MODEL_ERROR``, the target on a quiet machine) widened by the spread
between repeats and by the load average beyond the cores this process may use.
"""
from __future__ import annotations

import contextlib
import os
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, TypeVar

T = TypeVar("T")
MODEL_ERROR = 0.3  # +-30%: what an estimate aims at on a quiet machine
BUSY_LOAD = 0.9  # load average per usable core above which timings are taken to be disturbed
BUSY_SPREAD = 0.25  # median over best repeat above which timings are taken to be disturbed

# Timings of this machine, one per key the caller builds from everything the timing depends on (for DQN: the
# config's shapes, precision and device, study.trainers.dqn); nothing invalidates one within a process, as the
# machine stays the same. They shape estimates (`study plan`, scheduling's packing), never a run's result.
_CACHE: dict[Any, Any] = {}
_SPREADS: list[float] = []  # of every timing this process made


@dataclass(frozen=True)
class Timing:
    """Best and median of repeated calls, in seconds."""

    best: float
    median: float

    @property
    def spread(self) -> float:
        """Median over best, minus one: 0 on a quiet machine."""
        return self.median / self.best - 1 if self.best > 0 else 0.0


@contextlib.contextmanager
def worker_threads(n: int = 1):
    """Torch at the thread count sweep workers use (run_sweep's torch_threads=1) while timing."""
    torch = sys.modules.get("torch")
    if torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def time_call(fn: Callable[[], Any], repeats: int = 5, warmup: int = 1) -> Timing:
    """Time ``fn`` ``repeats`` times after ``warmup`` untimed calls, on one torch thread as a sweep worker
    runs; the best repeat is the least disturbed."""
    times = []
    with worker_threads():
        for _ in range(warmup):
            fn()
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    times.sort()
    timing = Timing(times[0], times[len(times) // 2])
    _SPREADS.append(timing.spread)
    return timing


def cached(key: Any, measure: Callable[[], T]) -> T:
    """``measure()`` once per process and key."""
    if key not in _CACHE:
        _CACHE[key] = measure()
    return _CACHE[key]


def cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def load_ratio() -> float:
    """One-minute load average per usable core (0 where the platform has none)."""
    try:
        return os.getloadavg()[0] / cores()
    except OSError:
        return 0.0


def conditions() -> str | None:
    """A one-line warning when the machine looked busy (load average, spread of repeats), else None."""
    notes = []
    ratio = load_ratio()
    if ratio > BUSY_LOAD:
        notes.append(f"load average {ratio * cores():.1f} on {cores()} cores")
    spread = max(_SPREADS[-20:], default=0.0)
    if spread > BUSY_SPREAD:
        notes.append(f"timing repeats differ by up to {spread:.0%}")
    if not notes:
        return None
    return "machine busy (" + ", ".join(notes) + "): runs may take longer than estimated, plan on a quiet machine"


class Estimate(float):
    """Estimated seconds, with ``low`` / ``high`` (the error band) and ``note`` (busy machine or None)."""

    low: float
    high: float
    note: str | None

    def __new__(cls, seconds: float, model_error: float = MODEL_ERROR) -> Estimate:
        obj = super().__new__(cls, seconds)
        disturbed = max(1.0, load_ratio()) * (1 + max(_SPREADS[-20:], default=0.0))
        obj.low = seconds * (1 - model_error) / disturbed
        obj.high = seconds * (1 + model_error) * disturbed
        obj.note = conditions()
        return obj

    def __reduce__(self):
        return (_rebuild, (float(self), self.low, self.high, self.note))

    def band(self) -> str:
        """'12 s (8.4-16 s)' style text: the estimate and its band."""
        return f"{fmt_seconds(float(self))} ({fmt_seconds(self.low)} to {fmt_seconds(self.high)})"


def _rebuild(seconds: float, low: float, high: float, note: str | None) -> Estimate:
    obj = float.__new__(Estimate, seconds)
    obj.low, obj.high, obj.note = low, high, note
    return obj


def fmt_seconds(s: float | None) -> str:
    """Human wall time: 45 s, 12 min, 3 h 20 min."""
    if s is None:
        return "?"
    if s < 10:
        return f"{s:.1f} s"
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    hours, minutes = divmod(round(s / 60), 60)  # whole minutes first: 7199 s is 2 h 0 min, not 1 h 60 min
    return f"{hours} h {minutes} min"
