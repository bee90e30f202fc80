"""A study's panels and their captions: each study declares name -> figure function, and the notebook's figure
sections (:class:`Caption`, shown by study.notebook.show); :func:`draw` saves the chosen panels."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

from ..figures import plots


@dataclass(frozen=True)
class Caption:
    """One figure section of a study's notebook: its heading, the paper's reading, then its panels and tables."""

    heading: str  # the section's heading, e.g. "Fig. 5: returns and loss"
    panels: tuple[str, ...] = ()  # the study's panels (PANELS keys) drawn below the text, in order
    shows: str = ""  # "What the paper shows.": the figure as the paper draws it
    look: str = ""  # "What to look for.": what the paper reads in it, and how the lines are told apart
    tables: tuple[str, ...] = ()  # the study's functions of the results whose tables follow the panels
    level: int = 2  # the heading's markdown level (2: a section, 3: a part of the one above)

    def __post_init__(self):  # the paragraphs are written wrapped in triple quotes: one paragraph each
        for key in ("shows", "look"):
            object.__setattr__(self, key, " ".join(getattr(self, key).split()))

    def markdown(self) -> str:
        """The heading and the two paragraphs, as the notebook shows them above the panels."""
        parts = ["#" * self.level + " " + self.heading]
        parts += [f"**What the paper shows.** {self.shows}"] if self.shows else []
        parts += [f"**What to look for.** {self.look}"] if self.look else []
        return "\n\n".join(parts)


def draw(panels: Mapping[str, Callable], results, out: str | Path, names: Sequence[str] | None = None,
         pdf: bool = True) -> list[Path]:
    """Draw and save (PNG, and PDF with ``pdf``, via study.figures.plots.save) the panels ``names`` (default: all);
    paths written."""
    unknown = [n for n in names or () if n not in panels]
    if unknown:
        raise ValueError(f"panel {unknown[0]!r}: unknown; choose from {', '.join(panels)}")
    saved: list[Path] = []
    for name in names or panels:
        saved += plots.save(panels[name](results), out, name, pdf)
    return saved
