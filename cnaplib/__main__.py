"""Command line: ``python -m cnaplib {train-executor,reproduce,report} ...``."""

from __future__ import annotations

import argparse
import sys


def _train_executor(args) -> int:
    from .weights import PRETRAINED, train_pretrained

    names = list(PRETRAINED) if args.name == "all" else [args.name]
    for name in names:
        info = train_pretrained(name, args.out_dir, progress=not args.quiet)
        scores = ", ".join(f"{fam}: {v['accuracy_mean']:.1f}% acc, MSE {v['mse_mean']:.3f}" for fam, v in info["validation"].items())
        print(f"{name}: trained in {info['training_seconds']:.1f}s; {scores}")
    return 0


def _budget(args) -> str:
    """--budget, else CNAP_BUDGET, else quick; a bad CNAP_BUDGET is a usage error, not a traceback.

    ``args.parser`` is the subcommand's parser, set with set_defaults, so the error reads as argparse's.
    """
    from .experiments import current_budget

    if args.budget is not None:
        return args.budget
    try:
        return current_budget()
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


def _reproduce(args) -> int:
    from fnmatch import fnmatchcase

    from .experiments import reproduce, runs_of
    from .memory import keep_freed_memory

    keep_freed_memory()  # long runs: reuse big buffers rather than page-fault them back in
    budget = _budget(args)
    run_ids = None
    if args.runs is not None or args.shard is not None:
        run_ids = [r.run_id for r in runs_of(args.name, budget)]
        if args.runs is not None:
            run_ids = [r for r in run_ids if fnmatchcase(r, args.runs)]
            if not run_ids:
                args.parser.error(f"--runs {args.runs!r} matches no run of {args.name} ({budget})")
        if args.shard is not None:
            k, n = _shard(args.shard, args.parser)
            run_ids = run_ids[k::n]
    summary = reproduce(args.name, budget, args.results_dir, progress=not args.quiet, run_ids=run_ids)
    print(
        f"{args.name} ({budget}): executed {len(summary.executed)} runs, skipped {len(summary.skipped)} "
        f"already done, in {summary.seconds:.1f}s; results in {summary.directory}"
    )
    return 0


def _report(args) -> int:
    from .figures import FIGURES, figure_data, save_figure
    from .report import format_table, table

    if args.name in FIGURES:
        if args.csv:
            for part, df in figure_data(args.name, args.budget, args.results_dir).items():
                print(f"# {part}")
                df.to_csv(sys.stdout, index=False)
            return 0
        text, paths = save_figure(args.name, args.budget, args.results_dir)
        print(text)
        for path in paths:
            print(f"figure written to {path}")
        return 0
    df = table(args.name, args.budget, args.results_dir)
    if args.csv:
        df.to_csv(sys.stdout, index=False)
    else:
        print(format_table(df))
    return 0


def main(argv: list[str] | None = None) -> int:
    from .experiments import BUDGETS, EXPERIMENTS, RESULTS_DIR
    from .figures import FIGURES
    from .report import TABLES
    from .weights import PRETRAINED, WEIGHTS_DIR

    parser = argparse.ArgumentParser(prog="python -m cnaplib", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train-executor", help="train a pretrained executor and save it with its provenance")
    p.add_argument("name", choices=[*PRETRAINED, "all"], help="which executor")
    p.add_argument("--out-dir", default=str(WEIGHTS_DIR), help="where NAME.pt and NAME.json go")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_train_executor)

    p = sub.add_parser("reproduce", help="run an experiment's missing runs and store one JSON per run")
    p.add_argument("name", choices=list(EXPERIMENTS), help="which experiment")
    p.add_argument("--budget", choices=BUDGETS, default=None, help="default: $CNAP_BUDGET, else quick")
    p.add_argument("--results-dir", default=str(RESULTS_DIR), help="root of the results store (default: %(default)s)")
    p.add_argument("--runs", default=None, metavar="GLOB", help="only the runs whose id matches GLOB, e.g. '*depth1*'")
    p.add_argument("--shard", default=None, metavar="K/N", help="only every N-th run from the K-th (0-based): run N processes side by side")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_reproduce, parser=p)

    p = sub.add_parser("report", help="print a table, or draw a figure: ours beside the dissertation's numbers")
    p.add_argument("name", choices=[*TABLES, *FIGURES], help="which table or figure (a figure is also written as PNG files)")
    p.add_argument("--budget", choices=BUDGETS, default=None, help="default: full where all its results exist, else quick")
    p.add_argument("--results-dir", default=str(RESULTS_DIR), help="root of the results store (default: %(default)s)")
    p.add_argument("--csv", action="store_true", help="print the table as CSV (one line per cell); a figure's numbers as CSV")
    p.set_defaults(func=_report, parser=p)

    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
