"""`make reproduce`: execute every notebook headless with papermill, then write summary.md.

Each notebook runs in notebooks/ with the parameters below into
``reports/<profile>/<notebook>.ipynb`` plus an HTML export; its figures,
``claims.json`` and ``run_info.json`` land in ``reports/<profile>/figures/<notebook>/``.
Runs come from the results store, so an interrupted reproduce restarts where it stopped.
"""
from __future__ import annotations

import json
import platform
import time
from pathlib import Path

NOTEBOOKS = (
    "scaling_ablation",
    "target_period",
    "entanglement",
    "qubit_scaling",
    "barren_plateau",
    "supervised",
)


def available_notebooks(root: Path) -> list[str]:
    """The notebooks of NOTEBOOKS present in <root>/notebooks, in order."""
    return [n for n in NOTEBOOKS if (root / "notebooks" / f"{n}.ipynb").exists()]


def execute_notebook(root: Path, name: str, out_dir: Path, parameters: dict, progress: bool = True) -> float:
    """Execute one notebook with papermill into out_dir (.ipynb and .html); returns seconds taken."""
    import nbformat
    import papermill as pm
    from nbconvert import HTMLExporter

    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{name}.ipynb"
    partial = out_dir / f".{name}.partial.ipynb"
    t0 = time.perf_counter()
    pm.execute_notebook(
        str(root / "notebooks" / f"{name}.ipynb"),
        str(partial),
        parameters=parameters,
        cwd=str(root / "notebooks"),
        kernel_name="python3",
        progress_bar=progress,
    )
    partial.replace(target)  # only a fully executed notebook gets the final name
    html, _ = HTMLExporter().from_notebook_node(nbformat.read(str(target), as_version=4))
    (out_dir / f"{name}.html").write_text(html)
    return time.perf_counter() - t0


def reproduce(
    profile: str = "paper",
    scheduler: str | None = None,
    device: str = "cpu",
    reports: str | Path = "reports",
    results: str | Path = "results",
    notebooks: list[str] | None = None,
    root: Path | None = None,
    progress: bool = True,
) -> Path:
    """Execute the notebooks for ``profile`` and write reports/<profile>/summary.md; returns its path."""
    from .notebook import project_root

    root = root or project_root()
    out = Path(reports).resolve() / profile
    figures = out / "figures"
    names = notebooks or available_notebooks(root)
    timings = {}
    for name in names:
        params = {
            "profile": profile,
            "device": device,
            "scheduler": scheduler,
            "results_dir": str(Path(results).resolve()),
            "figures_dir": str(figures),
        }
        print(f"[reproduce] {name} ({profile})", flush=True)
        timings[name] = execute_notebook(root, name, out, params, progress)
    path = out / "summary.md"
    tmp = out / ".summary.md.tmp"
    tmp.write_text(summary_markdown(profile, names, out, timings))
    tmp.replace(path)
    print(f"[reproduce] wrote {path}")
    return path


def _versions() -> dict:
    from .store import environment_meta

    meta = environment_meta()
    return meta.get("versions", meta)


def summary_markdown(profile: str, names: list[str], out: Path, timings: dict) -> str:
    """summary.md: per notebook its run time, store use, figures and claims table; then versions."""
    lines = [f"# qrl-study reproduction: profile `{profile}`", ""]
    lines.append(f"Generated {time.strftime('%Y-%m-%d %H:%M:%S')} on {platform.node()} ({platform.machine()}).")
    lines.append("")
    counts = {"holds": 0, "does not hold": 0, "not enough data": 0}
    body = []
    for name in names:
        folder = out / "figures" / name
        info = _read_json(folder / "run_info.json") or {}
        infos = info if isinstance(info, list) else [info]
        computed = sum(i.get("computed", 0) for i in infos)
        cached = sum(i.get("cached", 0) for i in infos)
        body += [f"## {name}", ""]
        body.append(
            f"Notebook: [{name}.ipynb]({name}.ipynb) ([HTML]({name}.html)); run time {timings.get(name, float('nan')):.0f} s; "
            f"runs computed {computed}, from the store {cached}."
        )
        body.append("")
        for png in sorted(folder.glob("*.png")):
            body.append(f"![{png.stem}](figures/{name}/{png.name})")
        body.append("")
        rows = _read_json(folder / "claims.json") or []
        if rows:
            body += ["| claim | numbers | verdict |", "|---|---|---|"]
            for row in rows:
                counts[row["verdict"]] = counts.get(row["verdict"], 0) + 1
                numbers = str(row["numbers"]).replace("|", "/").replace("\n", " ")
                body.append(f"| {row['claim']} | {numbers} | **{row['verdict']}** |")
            body.append("")
    lines.append(
        "Verdicts: " + ", ".join(f"{v} {k}" for k, v in counts.items()) + f"; total run time {sum(timings.values()):.0f} s."
    )
    lines.append("")
    lines += body
    lines += ["## Versions", "", "```", json.dumps(_versions(), indent=2, default=str), "```", ""]
    return "\n".join(lines)


def _read_json(path: Path):
    return json.loads(path.read_text()) if path.exists() else None
