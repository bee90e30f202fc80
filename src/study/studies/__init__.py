"""One module per paper study (notebook): its params file, its panels and its claims.

Every module has ``NAME``, ``PARAMS`` (its sweep file, relative to the project root),
``panels(results, out, names=None)`` (draws and saves its figures with study.figures.plots, returns the files),
``claims(results)`` (a list of study.judging.verdict.Verdict) and its notebook's text, which study.notebook.show
displays: ``CIRCUITS_HEADING``, ``CAPTIONS`` (one study.studies._panels.Caption per figure section: heading,
panels, what the paper shows, what to look for, tables) and ``CLAIMS_HEADING``. A new study is one module plus
one line here.
"""
from __future__ import annotations

from types import ModuleType

from ..base.config import ConfigError
from . import barren_plateau, entanglement, qubit_scaling, robustness, scaling_ablation, supervised, target_period

STUDIES: dict[str, ModuleType] = {
    m.NAME: m for m in (scaling_ablation, target_period, entanglement, qubit_scaling, barren_plateau, supervised,
                        robustness)
}


def names() -> list[str]:
    """Study (notebook) names in reproduce order."""
    return list(STUDIES)


def study(name: str) -> ModuleType:
    """The study module called ``name``; others fail naming the choices."""
    if name not in STUDIES:
        raise ConfigError(f"study {name!r}: unknown; choose from {', '.join(STUDIES)}")
    return STUDIES[name]
