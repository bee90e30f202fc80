"""Where the project's files are: the checkout (or installed copy) holding params/ and notebooks/, and
how relative results/, reports/ and figures/ folders and printed paths are taken from it."""
from __future__ import annotations

import os
import site
import sys
import sysconfig
from pathlib import Path

SHARE = Path("share") / "qrl-study"  # where `pip install .` puts params/ and notebooks/ (pyproject data-files)


def _checkout() -> Path | None:
    """The checkout holding params/ and notebooks/: the cwd or a parent, else the one this file lives in."""
    here = Path(__file__).resolve().parents[3]
    for base in [Path.cwd(), *Path.cwd().parents, here]:
        if (base / "params").is_dir() and (base / "notebooks").is_dir():
            return base
    return None


def project_root() -> Path:
    """Where params/ and notebooks/ are: a checkout (cwd, a parent or this file's), else the installed copy."""
    root = _checkout()
    if root is not None:
        return root
    for prefix in dict.fromkeys([sys.prefix, sysconfig.get_path("data"), site.getuserbase()]):
        if (Path(prefix) / SHARE / "params").is_dir():
            return Path(prefix) / SHARE
    raise FileNotFoundError("no params/ folder: run from a qrl-study checkout or `pip install` the package")


def params_file(name: str) -> Path:
    """The sweep file params/<name>.yaml of the project (a notebook's or study's parameters)."""
    return project_root() / "params" / f"{name}.yaml"


def work_root() -> Path:
    """What relative results/, reports/ and figures/ paths are taken from: the checkout, else the cwd."""
    return _checkout() or Path.cwd()


def shown_path(path: str | os.PathLike, root: Path | None = None) -> str:
    """``path`` relative to ``root`` (default :func:`work_root`) when inside it, else absolute: what notebooks
    and reports print, so that they carry no machine paths."""
    path, root = Path(path).resolve(), (root or work_root()).resolve()
    try:
        return str(path.relative_to(root))
    except ValueError:
        return str(path)


def resolve_dir(path: str | os.PathLike) -> Path:
    """``path`` as given when absolute, else under :func:`work_root` (the same from notebooks/ or the root)."""
    p = Path(path).expanduser()
    return p if p.is_absolute() else work_root() / p
