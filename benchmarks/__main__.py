"""Run benchmark modules and merge their results into benchmarks/latest.json (see package docstring)."""
from __future__ import annotations

import argparse
import datetime
import importlib
import importlib.metadata
import json
import os
import platform
import sys
import time
import traceback
from pathlib import Path

from benchmarks import targets
from study.base.fileio import write_json

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results.json"  # the committed record (--record)
LATEST = HERE / "latest.json"  # untracked: what `make bench` writes


def available() -> list[str]:
    """Short names of every benchmarks/bench_<name>.py."""
    return sorted(p.stem[len("bench_") :] for p in HERE.glob("bench_*.py"))


def _version(pkg: str) -> str | None:
    try:
        return importlib.metadata.version(pkg)
    except importlib.metadata.PackageNotFoundError:
        return None


def machine(threads: int) -> dict:
    """What produced the numbers: versions, CPU, threads, date."""
    import torch

    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "pennylane": _version("pennylane"),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "torch_threads": threads,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
    }


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.0f}"
    return str(v)


def table(rows: list[dict]) -> str:
    """Plain aligned text table of a list of flat dicts (columns in first-seen order)."""
    cols: list[str] = []
    for r in rows:
        cols += [c for c in r if c not in cols]
    cells = [[_fmt(r.get(c, "")) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    line = lambda vals: "  ".join(v.rjust(w) for v, w in zip(vals, widths))  # noqa: E731
    return "\n".join([line(cols), line(["-" * w for w in widths])] + [line(r) for r in cells])


def show(name: str, result: dict) -> None:
    print(f"\n== {name} ==")
    for key, value in result.items():
        if isinstance(value, list) and value and all(isinstance(r, dict) for r in value):
            print(f"{key}:")
            print(table(value))
        elif isinstance(value, dict):
            print(f"{key}: " + ", ".join(f"{k}={_fmt(v)}" for k, v in value.items()))
        else:
            print(f"{key}: {_fmt(value)}")


def merge(entries: dict[str, dict], path: Path = RESULTS) -> None:
    """Merge entries into the JSON file, keeping the other benchmarks' entries; atomic replace."""
    data = {}
    if path.exists():
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError:
            data = {}
    data.update(entries)
    write_json(path, data, sort_keys=True)


def main(argv: list[str] | None = None) -> int:
    names = available()
    ap = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    ap.add_argument("names", nargs="*", help=f"benchmarks to run (default all): {', '.join(names)}")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads for every benchmark (default 1)")
    ap.add_argument("--no-save", action="store_true", help="print only; write no file")
    ap.add_argument("--record", action="store_true",
                    help=f"merge into {RESULTS.name} (committed) instead of {LATEST.name}")
    args = ap.parse_args(argv)
    chosen = [n[len("bench_") :] if n.startswith("bench_") else n for n in args.names] or names
    unknown = [n for n in chosen if n not in names]
    if unknown:
        ap.error(f"unknown benchmark(s) {', '.join(unknown)}; available: {', '.join(names)}")

    import torch

    # Same thread count for every timed library (PennyLane's default.qubit runs on torch here too).
    torch.set_num_threads(args.threads)
    meta = machine(args.threads)
    failed, record = [], {}
    for name in chosen:
        t0 = time.perf_counter()
        try:
            result = importlib.import_module(f"benchmarks.bench_{name}").run()
        except Exception:  # one broken benchmark must not lose the others' results
            traceback.print_exc()
            failed.append(name)
            continue
        result = {**result, "meta": {**meta, "wall_s": round(time.perf_counter() - t0, 1)}}
        show(name, result)
        record[name] = result
        if not args.no_save:
            target = RESULTS if args.record else LATEST
            merge({name: result}, target)
            print(f"merged into {target}")
    print("\n== targets (benchmarks/targets.py; rows of this run only) ==")
    for row in targets.judge(record):
        print(f"- {row['target']}: {row['measured']}: {row['verdict']}")
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
