"""``cell bench plan``: planning time of the reorientation planner per rotation kind.

See :mod:`cell.bench.plan` for what is planned and measured.
"""

from __future__ import annotations

import argparse
import json

from cell.commands._args import positive_int

HELP = "time the reorientation planner on random parts, per rotation kind (0, 90, 180 degrees)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arm", default="panda", help="arm name in urdf/arms/ (default panda)")
    parser.add_argument(
        "--n", type=positive_int, default=20, help="parts per rotation kind (default 20)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the random parts")
    parser.add_argument(
        "--repick", action="store_true", help="parts on the pedestal instead of the input belt"
    )
    parser.add_argument("--json", action="store_true", help="one line of JSON (default indented)")


def main(args: argparse.Namespace) -> int:
    from cell.bench.plan import run_plan_benchmark

    figures = run_plan_benchmark(args.arm, args.n, args.seed, args.repick)
    print(json.dumps(figures) if args.json else json.dumps(figures, indent=2))
    return 0
