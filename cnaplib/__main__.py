"""Command line: python -m cnaplib {reproduce,verify,report,train-executor} ...

  reproduce NAME       run the runs of an experiment that have no result yet, one JSON file each
  verify NAME          rerun a sample of stored runs at the current code and compare bit for bit
  report NAME          print a table (or draw a figure) beside the dissertation's numbers;
                       --intervals adds IQMs and bootstrap intervals; `report verdicts`: every claim judged;
                       `report progress`: how far each sweep has come and how long the rest would take;
                       `report compare --other DIR`: each claim's verdict here and in a second store
  train-executor NAME  retrain a shipped pretrained executor

The parser is built from light modules only, so --help answers at once; torch and pandas are
imported by the command that needs them.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .devices import DEVICES
from .experiments.budgets import BUDGET_ENV, BUDGETS, current_budget
from .experiments.registry import EXPERIMENTS, OUTPUTS
from .experiments.store import RESULTS_DIR

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
"""cnaplib.weights.WEIGHTS_DIR, without importing torch for the help"""
REPORTS = list(dict.fromkeys(name for outputs in OUTPUTS.values() for name in outputs))
"""every table and figure, in the experiments' order"""
VERDICTS = "verdicts"
"""`report verdicts`: one line per claim of the dissertation's chapter 4 (cnaplib.verdicts)"""
PROGRESS = "progress"
"""`report progress`: runs declared, finished and running per experiment and setting (cnaplib.report.progress)"""
COMPARE = "compare"
"""`report compare --other DIR`: the claims and cells of a second store of the same runs beside ours
(cnaplib.verdicts.compare_stores)"""


def _train_executor(args) -> int:
    from .weights import PRETRAINED, train_pretrained

    if args.name != "all" and args.name not in PRETRAINED:
        args.parser.error(f"NAME must be one of {[*PRETRAINED, 'all']}, got {args.name!r}")
    names = list(PRETRAINED) if args.name == "all" else [args.name]
    for name in names:
        info = train_pretrained(name, args.out_dir, progress=not args.quiet)
        scores = ", ".join(f"{fam}: {v['accuracy_mean']:.1f}% acc, MSE {v['mse_mean']:.3f}" for fam, v in info["validation"].items())
        print(f"{name}: trained in {info['training_seconds']:.1f}s; {scores}")
    return 0


def _budget(args) -> str:
    """--budget, else CNAP_BUDGET, else quick; a bad CNAP_BUDGET is a usage error, not a traceback."""
    if args.budget is not None:
        return args.budget
    try:
        return current_budget()
    except ValueError as e:
        args.parser.error(str(e))


def _check_environment_budget(args) -> None:
    """A bad CNAP_BUDGET is refused even where --budget or the default decides."""
    if os.environ.get(BUDGET_ENV) is not None:
        try:
            current_budget()
        except ValueError as e:
            args.parser.error(str(e))


def _shard(text: str, parser) -> tuple[int, int]:
    """'K/N' -> (K, N) with 0 <= K < N, or a usage error."""
    try:
        k, n = (int(x) for x in text.split("/"))
        if not 0 <= k < n:
            raise ValueError
    except ValueError:
        parser.error(f"--shard must be K/N with 0 <= K < N, e.g. 0/2, got {text!r}")
    return k, n


def _selected_runs(args, budget: str) -> list[str] | None:
    """The run ids --runs and --shard select (None: all), or a usage error where they select none."""
    from fnmatch import fnmatchcase

    from .experiments import runs_of

    if args.runs is None and args.shard is None:
        return None
    run_ids = [r.run_id for r in runs_of(args.name, budget)]
    if args.runs is not None:
        run_ids = [r for r in run_ids if fnmatchcase(r, args.runs)]
        if not run_ids:
            args.parser.error(f"--runs {args.runs!r} matches no run of {args.name} ({budget})")
    if args.shard is not None:
        k, n = _shard(args.shard, args.parser)
        total, run_ids = len(run_ids), run_ids[k::n]
        if not run_ids:
            which = f" of the {total} runs --runs selects" if args.runs is not None else f" of {args.name}'s {total} runs ({budget})"
            args.parser.error(f"--shard {args.shard} selects no run{which}: use N <= {total}")
    return run_ids


def _jobs(text: str) -> int:
    """--jobs: an integer >= 1 (argparse names the flag in front of the message)."""
    try:
        jobs = int(text)
    except ValueError:
        jobs = 0
    if jobs < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1 (how many runs execute at once), got {text!r}")
    return jobs


def _ray_address(text: str) -> str:
    """--ray ADDRESS: auto, local, HOST:PORT or ray://HOST:PORT."""
    from .experiments.backends import RAY_ADDRESS

    if not RAY_ADDRESS.fullmatch(text):
        raise argparse.ArgumentTypeError(f"must be auto, local, HOST:PORT or ray://HOST:PORT (or nothing: a local cluster), got {text!r}")
    return text


def _reproduce(args) -> int:
    import importlib.util

    from .devices import DeviceError, resolve_device
    from .experiments import reproduce
    from .memory import keep_freed_memory

    budget = _budget(args)
    run_ids = _selected_runs(args, budget)
    if args.ray is None:
        try:  # refused here, before any run: on Ray the cluster's GPUs decide instead
            resolve_device(args.device)
        except DeviceError as e:
            args.parser.error(str(e))
    elif importlib.util.find_spec("ray") is None:
        args.parser.error("--ray needs Ray, which is not installed: pip install 'ray==2.60.0' (the version requirements.txt pins)")
    keep_freed_memory()  # long runs: reuse big buffers rather than page-fault them back in
    try:
        summary = reproduce(args.name, budget, args.results_dir, progress=not args.quiet, run_ids=run_ids,
                            jobs=args.jobs, ray=args.ray, device=args.device)
    except DeviceError as e:  # --device cuda on a Ray cluster without GPUs
        args.parser.error(str(e))
    text = (
        f"{args.name} ({budget}): executed {_runs(len(summary.executed))}, skipped {len(summary.skipped)} "
        f"already done, in {summary.seconds:.1f}s ({summary.backend}); results in {summary.directory}"
    )
    if summary.claimed_elsewhere:
        owners = sorted({str(p) for p in summary.claimed_elsewhere.values() if p is not None})
        n = len(summary.claimed_elsewhere)
        text += f"\n{_runs(n)} {'was' if n == 1 else 'were'} being executed by another process (PID {', '.join(owners) or '?'}): left to it"
    print(text)
    return 0


def _runs(n: int) -> str:
    return f"{n} run" + "s" * (n != 1)


def _describe_code(code: dict | None) -> str:
    from .experiments.provenance import code_identity

    if code is None:
        return "stored result records no code (written before results recorded their code)"
    here = "the current code" if code.get("fingerprint") == code_identity()["fingerprint"] else "other code than the current"
    commit = (code.get("commit") or "no commit")[:7] + (" with uncommitted changes" if code.get("dirty") else "")
    return f"stored result made by {here} (commit {commit})"


def _verify(args) -> int:
    from .experiments import verify

    budget = _budget(args)
    _check_results_dir(args)
    try:
        outcomes = verify(args.name, args.sample, budget, args.results_dir, runs=args.runs, seed=args.seed, progress=not args.quiet)
    except ValueError as e:
        args.parser.error(str(e))
    for o in outcomes:
        if o.identical:
            verdict = "identical"
        elif o.first_difference is not None:
            verdict = f"DIFFERENT at {o.first_difference}: stored {o.stored_value!r}, rerun {o.fresh_value!r}"
        else:
            verdict = "DIFFERENT keys, every value both hold identical"
        if o.key_changes:
            verdict += f" (keys only in the rerun: {', '.join(k[1:] for k in o.key_changes if k[0] == '+') or '-'}; " \
                       f"only stored: {', '.join(k[1:] for k in o.key_changes if k[0] == '-') or '-'})"
        if o.moved:
            verdict += "; moved: " + ", ".join(f"{k} {a:.6g} -> {b:.6g}" for k, (a, b) in o.moved.items())
        if not o.identical and o.hardware != "same":
            verdict += (" (rerun on a machine of other arithmetic than the stored run's: bit for bit is not to be expected)"
                        if o.hardware == "other" else " (the stored run did not record its machine's arithmetic)")
        print(f"{o.run_id}: {verdict} ({o.seconds:.1f}s); {_describe_code(o.stored_code)}")
    different = sum(not o.identical for o in outcomes)
    print(f"{args.name} ({budget}): {len(outcomes) - different} of {len(outcomes)} sampled runs reproduce bit for bit at the current code")
    return 1 if different else 0


def _check_results_dir(args) -> None:
    if not Path(args.results_dir).is_dir():
        args.parser.error(f"--results-dir {args.results_dir!r} is not a folder")


def _report(args) -> int:
    _check_environment_budget(args)
    _check_results_dir(args)
    if (args.other is not None) != (args.name == COMPARE):
        args.parser.error(f"--other goes with 'report {COMPARE}', and 'report {COMPARE}' needs --other DIR"
                          + ("" if args.other is None else f" (got report {args.name} --other {args.other})"))
    if args.name == COMPARE:
        return _report_compare(args)
    if args.name == VERDICTS:
        return _report_verdicts(args)
    if args.name == PROGRESS:
        return _report_progress(args)
    if args.name in OUTPUTS and args.name not in REPORTS:
        tables = OUTPUTS[args.name]
        print(f"{args.name} is an experiment; it feeds {', '.join(tables)}. Each in turn:\n")
        for i, name in enumerate(tables):
            _report_one(args, name)
            if i < len(tables) - 1:
                print()
        return 0
    return _report_one(args, args.name)


def _print_frames(args, frames, text) -> int:
    """--csv: the frame as CSV, or several under '# part' lines; else the text that text() formats."""
    if not args.csv:
        print(text())
        return 0
    for part, df in (frames.items() if isinstance(frames, dict) else [(None, frames)]):
        if part is not None:
            print(f"# {part}")
        df.to_csv(sys.stdout, index=False, float_format="%.6g")
    return 0


def _report_verdicts(args) -> int:
    from .verdicts import CSV_COLUMNS, format_verdicts, verdicts

    if args.intervals:
        args.parser.error("--intervals is for a table; 'report verdicts' shows every claim's interval already")
    df = verdicts(args.budget, args.results_dir)
    return _print_frames(args, df[CSV_COLUMNS], lambda: format_verdicts(df))


def _report_compare(args) -> int:
    from .verdicts import compare_stores, format_comparison

    if args.intervals:
        args.parser.error(f"--intervals is for a table; 'report {COMPARE}' shows each cell's interval already")
    if not Path(args.other).is_dir():
        args.parser.error(f"--other {args.other!r} is not a folder")
    claims, cells = compare_stores(args.other, args.budget or "full", args.results_dir)
    return _print_frames(args, {"claims": claims, "cells": cells}, lambda: format_comparison(claims, cells))


def _report_progress(args) -> int:
    from .report import PROGRESS_COLUMNS, format_progress, progress

    if args.intervals:
        args.parser.error("--intervals is for a table; 'report progress' counts runs")
    df = progress(args.budget or "full", args.results_dir)
    return _print_frames(args, df[PROGRESS_COLUMNS], lambda: format_progress(df))


def _report_one(args, name: str) -> int:
    from .figures import FIGURES, figure_data, save_figure
    from .report import format_intervals, format_table, intervals, table

    if args.intervals and name in FIGURES:
        args.parser.error(f"--intervals is for a table, and {name} is a figure")
    if args.intervals:
        df = intervals(name, args.budget, args.results_dir)
        return _print_frames(args, df, lambda: format_intervals(df))
    if name in FIGURES:
        if args.csv:
            return _print_frames(args, figure_data(name, args.budget, args.results_dir), None)
        text, paths = save_figure(name, args.budget, args.results_dir)
        print(text)
        for path in paths:
            print(f"figure written to {path}")
        return 0
    df = table(name, args.budget, args.results_dir)
    return _print_frames(args, df, lambda: format_table(df))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m cnaplib", description="\n\n".join(__doc__.split("\n\n")[:2]), formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Run 'python -m cnaplib COMMAND --help' for a command's options.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    budget_help = f"quick or full (default: ${BUDGET_ENV}, else quick)"
    results_help = f"root of the results store (default: {RESULTS_DIR})"

    p = sub.add_parser("reproduce", help="run an experiment's missing runs and store one JSON file per run")
    p.add_argument("name", choices=list(EXPERIMENTS), help="which experiment: %(choices)s")
    p.add_argument("--budget", choices=BUDGETS, default=None, help=budget_help)
    p.add_argument("--results-dir", default=str(RESULTS_DIR), help=results_help)
    p.add_argument("--runs", default=None, metavar="GLOB", help="only the runs whose id matches GLOB, e.g. '*depth1*'")
    p.add_argument("--shard", default=None, metavar="K/N", help="only every N-th run from the K-th (0-based), to split a sweep by hand; "
                   "processes without --shard share one sweep anyway, each claiming runs the others are not executing")
    p.add_argument("--jobs", type=_jobs, default=None, metavar="N",
                   help="execute N runs at once, in N local worker processes of one torch thread each (default: 1, in this "
                        "process); with --ray, at most N at once (default: one per CPU of the cluster)")
    p.add_argument("--ray", nargs="?", const="local", default=None, type=_ray_address, metavar="ADDRESS",
                   help="execute each run as a task on a Ray cluster: auto (the one 'ray start' made on this machine), "
                        "HOST:PORT, or with no ADDRESS (put the flag last) a local cluster started for the call; the results "
                        "come back here and are written here")
    p.add_argument("--device", choices=DEVICES, default="cpu",
                   help="where the runs train: cpu (the default), cuda, or auto (cuda where there is a GPU); set as "
                        "CNAP_DEVICE for the workers and recorded in every result")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_reproduce, parser=p)

    p = sub.add_parser("verify", help="rerun stored runs at the current code and compare them bit for bit (exit 1 on a difference)")
    p.add_argument("name", choices=list(EXPERIMENTS), help="which experiment: %(choices)s")
    p.add_argument("--sample", type=int, default=2, metavar="K", help="how many stored runs to rerun, chosen at random (default: 2)")
    p.add_argument("--budget", choices=BUDGETS, default=None, help=budget_help)
    p.add_argument("--results-dir", default=str(RESULTS_DIR), help=results_help)
    p.add_argument("--runs", default=None, metavar="GLOB", help="choose only among the runs whose id matches GLOB")
    p.add_argument("--seed", type=int, default=None, help="seed of the random choice (default: a fresh one)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_verify, parser=p)

    p = sub.add_parser("report", help="print a table, or draw a figure: ours beside the dissertation's numbers")
    p.add_argument("name", choices=[*REPORTS, *(n for n in EXPERIMENTS if n not in REPORTS), VERDICTS, PROGRESS, COMPARE],
                   help="a table or figure (a figure is also written as PNG files), or an experiment: all it feeds; "
                        "or verdicts: every claim of chapter 4 with its interval and verdict; or progress: runs finished, "
                        "running and left per experiment and setting, with the time the rest would take; or compare: "
                        "each claim's verdict here and in the store --other names (a second sample of the same runs, "
                        "made on another machine, say), and each cell both hold with the interval of their difference. "
                        "One of: %(choices)s")
    p.add_argument("--budget", choices=BUDGETS, default=None,
                   help="quick or full (default: full where all its results exist, else quick; for progress and compare, full)")
    p.add_argument("--results-dir", default=str(RESULTS_DIR), help=results_help)
    p.add_argument("--other", default=None, metavar="DIR", help="with compare: the root of the second store")
    p.add_argument("--csv", action="store_true", help="print the table as CSV (one line per cell); a figure's numbers as CSV")
    p.add_argument("--intervals", action="store_true",
                   help="a table's every cell with its IQM and 95%% stratified bootstrap intervals (of the IQM and the "
                        "mean) over seeds or test graphs, beside mean ± std; with --csv the header is "
                        "row,column,metric,ours_mean,ours_std,ours_iqm,iqm_ci_low,iqm_ci_high,mean_ci_low,mean_ci_high,n,paper_mean,budget")
    p.set_defaults(func=_report, parser=p)

    pretrained = sorted(path.stem for path in WEIGHTS_DIR.glob("*.json"))
    p = sub.add_parser("train-executor", help="train a pretrained executor and save it with its provenance")
    p.add_argument("name", metavar="NAME", help=f"which executor: {', '.join(pretrained)}, or all")
    p.add_argument("--out-dir", default=str(WEIGHTS_DIR), help="where NAME.pt and NAME.json go (default: %(default)s)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_train_executor, parser=p)

    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
