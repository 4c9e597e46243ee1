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


def main(argv: list[str] | None = None) -> int:
    from .weights import PRETRAINED, WEIGHTS_DIR

    parser = argparse.ArgumentParser(prog="python -m cnaplib", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train-executor", help="train a pretrained executor and save it with its provenance")
    p.add_argument("name", choices=[*PRETRAINED, "all"], help="which executor")
    p.add_argument("--out-dir", default=str(WEIGHTS_DIR), help="where NAME.pt and NAME.json go")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_train_executor)

    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
