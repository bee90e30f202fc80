"""Atomic writes, the one helper the package uses: write a hidden sibling, fsync, rename into place.

A reader sees the old file or the complete new one, never a half-written one; a
writer that dies leaves only a hidden ``.tmp-<name>-*`` sibling.
"""
from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import shutil
import sys
from pathlib import Path
from typing import Any, Iterator


def temp_sibling(path: str | os.PathLike, tag: str = "tmp") -> Path:
    """A fresh hidden name next to ``path`` that keeps its suffix (savefig and papermill read it)."""
    path = Path(path)
    return path.with_name(f".{tag}-{path.stem}-{os.getpid()}-{secrets.token_hex(4)}{path.suffix}")


def fsync_path(path: Path) -> None:
    """Flush a file, or every file of a folder, to disk."""
    files = [p for p in path.rglob("*") if p.is_file()] if path.is_dir() else [path]
    for f in files:
        fd = os.open(f, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def no_symlink(*paths: Path) -> None:
    """Raise OSError naming the first of ``paths`` that is a symbolic link: the store never follows one
    (docs/store.md#what-the-store-guarantees)."""
    for p in paths:
        if Path(p).is_symlink():
            raise OSError(errno.ELOOP, "a symbolic link, never followed", str(p))


def remove(path: Path) -> None:
    """Remove a file or folder if it exists (a symbolic link itself, never its target); cleanup never raises, and
    what cannot be removed is named on stderr."""
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
    except OSError as e:
        print(f"warning: {path}: cannot be removed ({e.strerror or e})", file=sys.stderr, flush=True)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, tag: str = "tmp") -> Iterator[Path]:
    """Yield a temporary path to write (a file, or a folder the block creates); on success it
    replaces ``path``, on any error it is removed. A folder is renamed only where ``path`` does not
    exist yet (POSIX refuses to replace a non-empty folder): the caller checks that first."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_sibling(path, tag)
    try:
        yield tmp
        fsync_path(tmp)
        os.replace(tmp, path)
    except BaseException:
        remove(tmp)
        raise


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | os.PathLike, obj: Any, **kw: Any) -> Path:
    """Write ``obj`` as indented JSON (plus a newline) to ``path`` atomically."""
    kw.setdefault("indent", 2)
    return write_text(path, json.dumps(obj, **kw) + "\n")
