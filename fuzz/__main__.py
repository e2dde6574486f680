"""python -m fuzz [--seconds N] [--examples K] [--target NAME ...] [--seed S]

Prints inputs tried and crashes per target; exit status 1 if anything crashed."""
from __future__ import annotations

import argparse
import sys

from fuzz import harness, targets


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m fuzz", description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=None,
                   help="total time budget, shared by the targets (default: one round each)")
    p.add_argument("--examples", type=int, default=200, help="inputs per round (default 200)")
    p.add_argument("--target", action="append", choices=targets.NAMES, default=None,
                   help="fuzz only this target (repeatable; default all)")
    p.add_argument("--seed", type=int, default=0, help="first round's seed (default 0)")
    args = p.parse_args(argv)
    built = targets.build(args.target)
    try:
        figures = harness.run(built, args.examples, args.seconds, args.seed)
    finally:
        for t in built:
            t.close()
    print(harness.report(figures), flush=True)
    return 1 if any(f.crashes for f in figures) else 0


if __name__ == "__main__":
    sys.exit(main())
