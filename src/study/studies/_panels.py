"""Drawing a study's panels: each study declares name -> figure function; this saves the chosen ones."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Mapping, Sequence

from .. import plots


def draw(panels: Mapping[str, Callable], results, out: str | Path, names: Sequence[str] | None = None) -> list[Path]:
    """Draw and save (PNG and PDF, via study.plots.save) the panels ``names`` (default: all); paths written."""
    unknown = [n for n in names or () if n not in panels]
    if unknown:
        raise ValueError(f"panel {unknown[0]!r}: unknown; choose from {', '.join(panels)}")
    saved: list[Path] = []
    for name in names or panels:
        saved += plots.save(panels[name](results), out, name)
    return saved
