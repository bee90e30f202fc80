"""The terminal's progress bars of a sweep: one over its tasks, one per running task (postfix from the kind).
"""
from __future__ import annotations

from tqdm import tqdm  # the terminal's bars: tqdm.auto in a notebook kernel warns on stderr (no ipywidgets)

from ..base.calibrate import fmt_seconds


class Bars:
    """tqdm bars: one over tasks (a task is a run, or several runs packed together, or a shard of one),
    one per task while it runs (postfix from the kind). A finished task's bar gives way to one line above the
    bars, so that nothing printed after the sweep lands on a bar left behind."""

    def __init__(self, enabled: bool, labels: dict[int, str], total: int, name: str):
        self.enabled, self.labels, self.bars, self.done = enabled, labels, {}, set()
        self.overall = None
        if enabled:
            self.overall = tqdm(total=total, desc=f"{name or 'sweep'}: tasks", unit="task", position=0)

    def handle(self, msg: tuple) -> None:
        if not self.enabled:
            return
        event, rid, done, total, postfix = msg
        if rid in self.done:
            return
        bar = self.bars.get(rid)
        if bar is None and event != "end":
            bar = self.bars[rid] = tqdm(desc=self.labels[rid], total=total or None, leave=False)
        if event == "progress" and bar is not None:
            if total and bar.total != total:
                bar.total = total
            bar.set_postfix(postfix, refresh=False)
            bar.update(done - bar.n)  # update() refreshes at most every mininterval

    def finished(self, rid: int, ok: bool) -> None:
        if not self.enabled:
            return
        self.done.add(rid)
        bar = self.bars.pop(rid, None)
        if bar is not None:
            elapsed = fmt_seconds(bar.format_dict.get("elapsed", 0.0))
            bar.close()
            tqdm.write(f"{self.labels[rid]}: {'done' if ok else 'FAILED'} in {elapsed}"
                            + (f" ({bar.postfix})" if bar.postfix else ""))
        self.overall.update(1)

    def close(self) -> None:
        if self.enabled:
            for bar in self.bars.values():
                bar.close()
            self.overall.close()
