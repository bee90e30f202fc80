"""Command line: ``python -m study <command> ...``.

Each command is one function registered with :func:`subcommand`; its
``arguments`` callback adds its options (the helpers below add the shared
ones). Bad input (unknown key, wrong type or value, missing profile or file)
exits with status 2 and a one-line message before any compute starts.

A command imports the modules it uses when it runs, not when the parser is built: ``python -m study --help``
loads argparse, numpy and three modules of the package (0.25 to 0.5 s on the 2-core machine, as busy as it
was) instead of torch, matplotlib, PennyLane and every command's modules (6 to 13 s), and a command loads only
what it uses (``study ls`` never loads matplotlib; benchmarks/bench_cli.py measures the start-up).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .base.config import ConfigError
from .base.paths import params_file, project_root, work_root

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


@dataclass(frozen=True)
class Command:
    name: str
    help: str
    arguments: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


COMMANDS: dict[str, Command] = {}


def subcommand(name: str, help: str, arguments: Callable[[argparse.ArgumentParser], None] = lambda p: None):
    """Register the decorated ``fn(args) -> exit status`` as ``python -m study <name>``."""

    def register(fn: Callable[[argparse.Namespace], int]):
        COMMANDS[name] = Command(name, help, arguments, fn)
        return fn

    return register


class UsageError(ConfigError):
    """A command-line argument is malformed."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2, no usage dump)."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see --help)\n")


# shared arguments ---------------------------------------------------------------------------

def sweep_arguments(p: argparse.ArgumentParser) -> None:
    """A sweep file, its profile and config overrides."""
    p.add_argument("sweep", help="sweep file, e.g. params/scaling_ablation.yaml")
    p.add_argument("--profile", default="paper", help="profile of the sweep file (default: paper)")
    p.add_argument("--device", choices=["cpu", "cuda", "auto"], default=None,
                   help="set every run's device; auto: CUDA for the runs it measures faster (default: the sweep's)")
    set_argument(p)
    p.add_argument("--only", action="append", default=[], metavar="AXIS=V1,V2",
                   help="only the runs whose axis (or group) has one of these labels, e.g. qubits=2,4; repeatable "
                        "(values of one axis add up, different axes narrow down)")


def set_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a (dotted) config key in every run, value parsed as YAML; repeatable, and one "
                        "--set may hold several: --set 'lr.variational=0.01 dqn.batch_size=32'")


def folder(path: str | os.PathLike) -> str:
    """A folder named on the command line, taken from the current directory like every CLI path (a notebook
    takes relative folders from the checkout root instead: study.base.paths.resolve_dir)."""
    return os.path.abspath(os.path.expanduser(path))


def store_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--results", default=None, metavar="DIR", help="results store (default: results)")


def default_store() -> str:
    """``results`` in the current folder, the store a command uses when --results names none; refused inside a
    checkout's notebooks/, where it would be a second store beside the checkout's own."""
    here, notebooks = Path.cwd().resolve(), (work_root() / "notebooks").resolve()
    if here == notebooks or notebooks in here.parents:
        raise UsageError(f"the current folder is {notebooks.parent.name}/notebooks/, where results/ would be a "
                         f"second store beside {notebooks.parent.name}/results/; run from the checkout root, or "
                         "name the store: --results DIR")
    return "results"


def executor_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on this Dask scheduler (store DIR must be shared with its workers)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: cpu count; 0 runs in this process)")


def parse_overrides(items: list[str], device: str | None = None) -> dict[str, Any]:
    """``["a.b=3", "c=[x, y] d=1"]`` -> ``{"a.b": 3, "c": ["x", "y"], "d": 1}`` (values parsed as YAML; one
    ``--set`` may hold several assignments, as make's ``SET="k=v k2=v2"`` passes them)."""
    from .pipeline.overrides import parse_assignments
    from .pipeline.sweep_file import SweepError
    try:
        out = parse_assignments(items)
    except SweepError as e:
        raise UsageError(str(e)) from None
    for key, value in out.items():
        if value is None:  # in a sweep's Python overrides None means "not given"; on the command line it is a typo
            raise UsageError(f"--set {key}=null: null is not a value for {key}; give a value, or leave the --set "
                             f"out to keep the sweep's own")
    if device is not None:
        out["device"] = device
    return out


def load_sweep_from_args(args: argparse.Namespace):
    from .pipeline.sweep import load_sweep
    sweep = load_sweep(args.sweep, args.profile, parse_overrides(args.overrides, args.device), args.only)
    if sweep.note:
        print(sweep.note, file=sys.stderr)
    return sweep



# commands -----------------------------------------------------------------------------------

def _plan_arguments(p: argparse.ArgumentParser) -> None:
    sweep_arguments(p)
    store_arguments(p)
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local workers to divide the estimate over (default: cpu count)")


@subcommand("plan", "print the runs of a sweep, their work and estimated wall time", _plan_arguments)
def cmd_plan(args: argparse.Namespace) -> int:
    from .base.calibrate import conditions, fmt_seconds
    from .records.kinds import kind as run_kind
    from .records.preflight import available_memory
    from .records.store import Store
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}: must be 1 or more")
    sweep = load_sweep_from_args(args)
    store = Store(args.results)
    kinds = {name: run_kind(name) for name in dict.fromkeys(s.kind for s in sweep.runs)}  # a variants file mixes
    estimable = all(k.estimates for k in kinds.values())
    free = {}
    rows, totals, estimates, missing, failures = [], {}, [], [], []
    for spec in sweep.runs:
        device = str(getattr(spec.config, "device", "cpu"))
        if device not in free:
            try:
                free[device] = available_memory(device)
            except Exception:  # no such device here: `run` says so
                free[device] = None
        kind = kinds[spec.kind]
        row, est, work, cached = _plan_row(spec, store, kind.work, kind.estimate_seconds if estimable else None,
                                           failures, free[device])
        for k, v in work.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                totals[k] = totals.get(k, 0) + v
        rows.append(row)
        estimates.append(est)
        if not cached:
            missing.append(est)
    header = ("group", "tags", "agents", "work", "memory", "estimate", "")
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    print(f"{sweep.name} ({sweep.kind}), profile {sweep.profile}: {sweep.description}".rstrip(": "))
    for r in [header, *rows]:
        print("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    workers = args.workers if args.workers else (os.cpu_count() or 1)
    n_cached = len(rows) - len(missing)
    print(f"{len(rows)} runs ({n_cached} cached); totals: "
          + ", ".join(f"{k}={_num(v)}" for k, v in totals.items()))
    if not estimable:
        print("estimate: not available for this kind")
    elif failures:
        print(f"estimate: not available ({failures[0]})")
    else:
        todo = [e for e in missing if e is not None]
        rest = _planned(sweep, store, workers, args.results, len(todo)) if todo else f"all runs are in {args.results}"
        print(f"estimated wall time on this machine: {fmt_seconds(sum(estimates))} for all runs "
              f"in one process; {rest}")
        note = conditions()  # a busy machine while calibrating
        if note:
            print(note)
    return EXIT_OK


def _planned(sweep, store, workers: int, results: str, n_missing: int) -> str:
    """Makespan of the missing runs as study.pipeline.scheduling will run them (packs, shards), with its band."""
    from .base.calibrate import fmt_seconds
    from .pipeline.scheduling import forecast
    span, tasks = forecast([s for s in sweep.runs if not store.contains(s.kind, s.config)], store, workers)
    return (f"{fmt_seconds(span)} (band {fmt_seconds(span.low)} to {fmt_seconds(span.high)}) for the {n_missing} "
            f"runs not in {results} as {tasks} tasks (packed and sharded) on {min(workers, tasks)} local workers")


def _plan_row(spec, store, work_fn, est_fn, failures: list[str], free: float | None):
    """(row of the plan table, estimated seconds, work with agents, cached) of one run."""
    from .base.calibrate import fmt_seconds
    from .base.errors import one_line
    from .records.preflight import fmt_bytes, memory_estimate
    work = dict(work_fn(spec.config)) if work_fn else {}
    memory = sum(memory_estimate(spec.kind, spec.config).values()) or None
    est = None
    if memory and free and memory > free:  # its calibration would not fit either
        failures.append(f"run {spec.label} needs about {fmt_bytes(memory)}, more than the {fmt_bytes(free)} free")
    elif est_fn is not None and not failures:  # one failed calibration is enough to know
        try:
            est = float(est_fn(spec.config))
        except Exception as e:  # an estimate must never stop a plan; say why it is missing
            failures.append(f"its calibration failed: {one_line(e)}")
    cached = store.contains(spec.kind, spec.config)
    agents = work.pop("agents", getattr(spec.config, "agents", "-"))
    tags = " ".join(f"{a}={v}" for a, v in spec.short_tags.items()) or "-"
    note = "cached" if cached else ("exceeds free memory" if memory and free and memory > free else "")
    row = (spec.group, tags, str(agents), " ".join(f"{k}={_num(v)}" for k, v in work.items()),
           fmt_bytes(memory), fmt_seconds(est), note)
    return row, est, {"agents": agents, **work}, cached


def _num(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 10000:
        return f"{v:,}"
    return str(v)


def _run_arguments(p: argparse.ArgumentParser) -> None:
    sweep_arguments(p)
    store_arguments(p)
    executor_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    reference_argument(p)


def reference_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--reference", default=None, metavar="DIR",
                   help="also judge the claims on the runs in DIR (a results store or digests, e.g. "
                        "reports/paper/digests) and show both verdicts side by side")


@subcommand("run", "compute the missing runs of a sweep into the results store", _run_arguments)
def cmd_run(args: argparse.Namespace) -> int:
    from .compare import print_claims
    from .pipeline.executors import Execution, run_sweep
    from .records.store import Store
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers {args.workers}: must be 0 (in this process) or more")
    sweep = load_sweep_from_args(args)
    store = Store(folder(args.results))
    print(f"results store: {store.root}", flush=True)
    results = run_sweep(sweep, store,
                        Execution(scheduler=args.scheduler, workers=args.workers, progress=not args.no_progress))
    if args.no_progress:
        print(results.summary())
    if args.reference:
        print_claims(sweep, args.results, args.reference)
    return EXIT_OK


def _validate_arguments(p: argparse.ArgumentParser) -> None:
    store_arguments(p)
    p.add_argument("--episodes", type=int, default=None, help="episodes per agent (default: 300)")
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu")


@subcommand("validate", "learning check: 10 agents of the Fig. 3 CartPole re-uploading model", _validate_arguments)
def cmd_validate(args: argparse.Namespace) -> int:
    from .validate import validate
    if args.episodes is not None and args.episodes < 1:  # 0 would otherwise mean the 300-episode default
        raise UsageError(f"--episodes {args.episodes}: must be 1 or more")
    print(validate(args.results, episodes=args.episodes, device=args.device))
    return EXIT_OK


VERIFY_EPISODES = 100  # study.verify.DEFAULT_EPISODES, written here so that --help need not load the trainers
# (tests/faces/test_without_pennylane.py checks the two agree)


def _verify_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=int, default=None,
                   help=f"DQN episodes retrained per run (default: {VERIFY_EPISODES}; 3.5 min for the sample here)")
    p.add_argument("--reference", default="reports/paper/digests", metavar="DIR",
                   help="the digests to check (default: reports/paper/digests)")
    p.add_argument("--run", dest="runs", action="append", default=[], metavar="KEY",
                   help="check this digest instead of the sample; repeatable")
    set_argument(p)


@subcommand("verify", "retrain the beginning of a sample of reference runs and compare with their digests",
            _verify_arguments)
def cmd_verify(args: argparse.Namespace) -> int:
    from .verify import DEFAULT_EPISODES, SAMPLE, verify
    if args.episodes is not None and args.episodes < 1:
        raise UsageError(f"--episodes {args.episodes}: must be 1 or more")
    reference = folder(args.reference)
    if not os.path.isdir(reference) and not os.path.isabs(args.reference):
        reference = str(project_root() / args.reference)  # from anywhere: the checkout's reference
    if not os.path.isdir(reference):
        raise UsageError(f"--reference {args.reference}: no such folder")
    runs = tuple(("run", k) for k in args.runs) or SAMPLE
    ok = verify(reference, runs, args.episodes or DEFAULT_EPISODES, overrides=parse_overrides(args.overrides))
    print("verify: every run matches or is statistically equivalent" if ok else "verify: FAILED (see above)")
    return EXIT_OK if ok else EXIT_FAILED


def _sign_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("reference", nargs="?", default="reports/paper/digests", metavar="DIR",
                   help="the digest folder to sign (default: reports/paper/digests)")


@subcommand("sign", "write the manifest of a digest folder (each digest's sha256, config hash and kind, and the "
            "sha256 of its claims.json files) that report, claims, compare and verify check", _sign_arguments)
def cmd_sign(args: argparse.Namespace) -> int:
    from .records import digest
    reference = folder(args.reference)
    if not digest.is_digest_folder(reference):
        raise UsageError(f"{args.reference}: not a digest folder (no index.json)")
    print(f"signed: {digest.write_manifest(reference)}")
    return EXIT_OK


def _reproduce_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="paper", help="profile of every sweep file (default: paper)")
    p.add_argument("--device", choices=["cpu", "cuda", "auto"], default="cpu",
                   help="every run's device; auto: CUDA for the runs it measures faster")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="send the sweeps to this Dask scheduler")
    p.add_argument("--reports", default="reports", metavar="DIR", help="output folder (default: reports)")
    store_arguments(p)
    p.add_argument("--notebook", action="append", default=None, help="only this notebook (repeatable)")
    set_argument(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars in the terminal")


@subcommand("reproduce", "execute every notebook headless into reports/<profile>/ with summary.md",
            _reproduce_arguments)
def cmd_reproduce(args: argparse.Namespace) -> int:
    from .pipeline.sweep_file import sweep_profiles
    from .reproduce import failed, notebook_names, reproduce, statuses
    known = notebook_names()
    for name in args.notebook or []:
        if name not in known:
            raise UsageError(f"--notebook {name!r}: unknown; choose from {', '.join(known)}")
    names = args.notebook or None
    for name in names or known:
        path = params_file(name)
        if path.exists() and args.profile not in sweep_profiles(path):
            known = ", ".join(sweep_profiles(path))
            raise UsageError(f"--profile {args.profile!r}: not in {path.name} (profiles: {known})")
    summary = reproduce(args.profile, scheduler=args.scheduler, device=args.device, reports=folder(args.reports),
                        results=folder(args.results), notebooks=names, progress=not args.no_progress,
                        overrides=parse_overrides(args.overrides))
    return EXIT_FAILED if failed(statuses(summary.parent)) else EXIT_OK


def _ls_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", nargs="*", help="sweep files, e.g. params/target_period.yaml (default: all in params/)")
    p.add_argument("--profile", default=None, help="only this profile (default: every profile of each file)")
    set_argument(p)
    store_arguments(p)


def _ls_sweep(sweep, store) -> int:
    """Print one sweep's runs, stored or missing, label next to hash; returns how many are missing."""
    from .base.calibrate import fmt_seconds
    from .pipeline.specs import command
    print(f"{sweep.name}, profile {sweep.profile}: {sweep.description}".rstrip(": "))
    missing = 0
    for spec in sweep.runs:
        result = store.get(spec.kind, spec.config)
        key = store.key(spec.kind, spec.config)[:12]
        if result is None:
            missing += 1
            print(f"  missing  {key}  {spec.label}")
            continue
        meta = result.meta or {}
        when = str(meta.get("ended", ""))[:16].replace("T", " ")
        wall = fmt_seconds(meta.get("wall_seconds")) if meta.get("wall_seconds") is not None else ""
        if meta.get("resumed"):
            wall = f"{wall} after resuming".strip()
        elif meta.get("shard_seconds"):
            wall = f"{len(meta['shard_seconds'])} shards, {fmt_seconds(sum(meta['shard_seconds']))} of compute"
        print(f"  stored   {key}  {spec.label}  ({', '.join(x for x in (wall, when) if x)})")
    n = len(sweep.runs)
    todo = f"; compute: {command(sweep)}" if missing else ""
    print(f"  {n - missing} of {n} stored, {missing} missing{todo}")
    return missing


@subcommand("ls", "list what the results store holds and lacks per sweep (labels next to hashes)", _ls_arguments)
def cmd_ls(args: argparse.Namespace) -> int:
    from .pipeline.sweep import load_sweep
    from .pipeline.sweep_file import sweep_profiles
    from .records.store import Store
    files = args.sweep or sorted(str(p) for p in (project_root() / "params").glob("*.yaml"))
    store = Store(folder(args.results))
    empty = "" if store.root.is_dir() else " (no such folder: nothing is stored there yet)"
    print(f"results store: {store.root}{empty}")
    overrides = parse_overrides(args.overrides)
    for path in files:
        profiles = [args.profile] if args.profile else sweep_profiles(path)
        for profile in profiles:
            _ls_sweep(load_sweep(path, profile, overrides), store)
    return EXIT_OK


def _store_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("action", choices=["check"], help="check: verify every stored run (every file, digests included) "
                   "and every checkpoint and record of runs in progress (.partial/), and remove stale temp folders")
    p.add_argument("--repair", action="store_true",
                   help="move damaged runs and .partial/ files to <DIR>/.quarantine/ (a sweep recomputes them) and "
                        "make damaged digests again from metrics.npz")
    store_arguments(p)


@subcommand("store", "verify the results store (checksums, configs) and remove stale temporary folders",
            _store_arguments)
def cmd_store(args: argparse.Namespace) -> int:
    from .pipeline.store_check import check_store
    from .records.store import Store
    if not os.path.isdir(args.results):
        raise UsageError(f"--results {args.results}: no results store there (not a folder)")
    found = check_store(Store(args.results), repair=args.repair)
    for line in found.lines():
        print(line)
    return EXIT_FAILED if found.left() else EXIT_OK


def _claims_arguments(p: argparse.ArgumentParser) -> None:
    sweep_arguments(p)
    store_arguments(p)
    p.add_argument("--json", action="store_true", help="print claims.json records (numbers, robustness) instead")
    reference_argument(p)


@subcommand("claims", "print a study's verdict table from stored results or digests (nothing is trained)",
            _claims_arguments)
def cmd_claims(args: argparse.Namespace) -> int:
    from .compare import load_reference, side_by_side, study_of, wanted
    from .judging.claims_table import robustness_tally
    from .judging.claims_table import tally as claims_tally
    from .judging.verdict import records as claim_records
    from .judging.verdict import verdict_table
    from .notebook import compute_or_load
    from .pipeline.specs import command
    sweep = load_sweep_from_args(args)
    study = study_of(sweep)
    reference = load_reference(sweep, wanted(folder(args.reference), sweep)) if args.reference else None
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # the store's progress notes are not the table
            results, info = compute_or_load(sweep, folder(args.results), stored_only=True)
    except LookupError:  # none of the runs is stored
        results, info = [], {"missing": [s.label for s in sweep.runs]}
    if info.get("missing"):
        missing = info["missing"]
        print(f"python -m study claims: {len(missing)} of {len(sweep.runs)} runs not in {args.results} (first: "
              f"{missing[0]}); compute them with: {command(sweep)}", file=sys.stderr)
        return EXIT_FAILED
    verdicts = study.claims(results)
    if args.json:
        records = claim_records(verdicts, sweep.profile)
        print(json.dumps({"claims": records, "reference": reference.describe(), "reference_claims": reference.records}
                         if reference else records, indent=2, default=str))
    else:
        versus = f" against {reference.describe()}" if reference else ""
        print(f"{study.NAME}, profile {sweep.profile}: {len(verdicts)} verdicts from {args.results}{versus}")
        rows = claim_records(verdicts, sweep.profile)
        print(f"verdicts: {claims_tally(rows).sentence()}"
              + (f"; {robustness_tally(rows)}" if any(r.get("choice") for r in rows) else ""))
        print(side_by_side(verdicts, sweep.profile, reference) if reference else verdict_table(verdicts, sweep.profile))
    return EXIT_OK


def _compare_arguments(p: argparse.ArgumentParser) -> None:
    sweep_arguments(p)
    store_arguments(p)
    executor_arguments(p)
    p.add_argument("--reference", default=None, metavar="DIR",
                   help="the runs to draw dashed (a results store or digests; default: reports/paper/digests)")
    p.add_argument("--out", default=os.path.join("reports", "compare"), metavar="DIR",
                   help="where <sweep>-<profile>-<overrides>/compare.md, its figures and index.html go "
                        "(default: reports/compare)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


@subcommand("compare", "run a sweep (what is missing) and draw it against the reference, both verdicts side by side",
            _compare_arguments)
def cmd_compare(args: argparse.Namespace) -> int:
    from .compare import compare
    from .pipeline.executors import Execution
    sweep = load_sweep_from_args(args)
    print(f"results store: {folder(args.results)}", flush=True)
    compare(sweep, folder(args.results), args.reference and folder(args.reference), folder(args.out),
            Execution(scheduler=args.scheduler, workers=args.workers, progress=not args.no_progress))
    return EXIT_OK


def _report_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="paper", help="profile to redraw (default: paper)")
    p.add_argument("--reports", default="reports", metavar="DIR",
                   help="reports folder; digests are read from DIR/<profile>/digests (default: reports)")
    p.add_argument("--export", default=None, metavar="RESULTS_DIR",
                   help="first write the digests of every run of the profile stored in RESULTS_DIR")
    p.add_argument("--notebook", action="append", default=None, help="only this notebook (repeatable)")


@subcommand("report", "redraw every figure, claims table and summary.md of a profile from its digests (no training)",
            _report_arguments)
def cmd_report(args: argparse.Namespace) -> int:
    from .report import report
    from .reproduce import failed, notebook_names, statuses
    for name in args.notebook or []:
        if name not in notebook_names():
            raise UsageError(f"--notebook {name!r}: unknown; choose from {', '.join(notebook_names())}")
    summary = report(args.profile, reports=folder(args.reports), export_from=args.export and folder(args.export),
                     notebooks=args.notebook)
    return EXIT_FAILED if failed(statuses(summary.parent)) else EXIT_OK


# entry point --------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m study", description="qrl-study: sweeps, results store and reports")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (anywhere on the line)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for cmd in COMMANDS.values():
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help)
        cmd.arguments(p)
        p.set_defaults(_run=cmd.run)
    return parser


EXIT_TERMINATED = 143  # 128 + SIGTERM
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE: the reader of our output went away (python -m study ls | head)


class _Terminated(KeyboardInterrupt):
    """SIGTERM (timeout, batch schedulers), handled like Ctrl-C."""


def _on_sigterm(signum, frame):
    raise _Terminated()


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the command; returns the exit status. Every error is one line on
    stderr (``--debug`` anywhere on the line re-raises it with its traceback)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    args = build_parser().parse_args([a for a in argv if a != "--debug"])
    prog = f"python -m study {args.command}"
    try:
        if getattr(args, "results", "") is None:
            args.results = default_store()
        elif isinstance(getattr(args, "results", None), str) and not args.results.strip():
            raise UsageError(f"--results {args.results!r}: names no folder (the current folder would become the store)")
    except UsageError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        previous = None
    try:
        status = args._run(args)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's flush at exit
        return status
    except BrokenPipeError:
        with contextlib.suppress(OSError):  # no second error when Python flushes stdout at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt as e:
        if debug:
            raise
        what = "terminated" if isinstance(e, _Terminated) else "interrupted"
        print(f"{prog}: {what} ({e.args[0] if e.args and e.args[0] else 'completed runs are stored'})", file=sys.stderr)
        return EXIT_TERMINATED if isinstance(e, _Terminated) else EXIT_INTERRUPTED
    except Exception as e:
        if debug:
            raise
        code, text = _describe(e)
        print(f"{prog}: {text}", file=sys.stderr)
        return code
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _describe(e: Exception) -> tuple[int, str]:
    """(exit status, message) of an error: usage errors exit 2, failed runs list one line each."""
    from .base.errors import one_line

    backends = sys.modules.get("study.pipeline.backends")  # not loaded: the error cannot be one of its SweepRunErrors
    if isinstance(e, ConfigError):
        return EXIT_USAGE, f"error: {one_line(e)}"
    if backends is not None and isinstance(e, backends.SweepRunError):
        return EXIT_FAILED, str(e)
    return EXIT_FAILED, f"error: {one_line(e)} (--debug shows the traceback)"
