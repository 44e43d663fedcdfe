"""``cell experiment converge``: window accuracy against parts seen (seed 000 §V, Figs 6-7,
Tables III-IV)."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

HELP = "self-supervised rotation learning: window accuracy vs parts seen (seed 000 Figs 6-7)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Run the cell for --parts parts, --repeats times with seeds --seed, --seed+1, ... on a "
        "local process pool, each from a fresh memory, and report the window accuracy over "
        "the last 100 parts (ground truth and camera 2's own verdict), the parts until 95 %% "
        "and the accuracy after it. --motion placed skips the arm (the part is put in the "
        "commanded goal pose and settles by physics); it exists only in experiments and is "
        "labelled in every output. --table III runs every descriptor with and without prior, "
        "--table IV every learning approach with and without prior, on the given classes."
    )
    parser.add_argument("--classes", default="all", choices=["WP1", "WP2", "WP3", "all"])
    parser.add_argument(
        "--lighting", default="uncontrolled", choices=["controlled", "uncontrolled"]
    )
    parser.add_argument(
        "--descriptor",
        default="mln",
        choices=["mln", "sift", "brisk", "orb", "zernike", "histogram"],
    )
    parser.add_argument("--prior", default="without", choices=["with", "without"])
    parser.add_argument(
        "--learner", default="mln", choices=["mln", "label-spreading", "self-training"],
        help="learning approach (Table IV; the seed's LWE/TSVM/WNN are replaced by "
        "scikit-learn's label spreading and self-training)",
    )  # fmt: skip
    parser.add_argument("--parts", type=int, default=300, help="parts per repeat")
    parser.add_argument("--repeats", type=int, default=1, help="independent seeded repeats")
    parser.add_argument("--seed", type=int, default=0, help="first seed")
    parser.add_argument("--motion", default="placed", choices=["full", "placed"])
    parser.add_argument("--workers", type=int, default=1, help="processes in the pool")
    parser.add_argument("--validation-threshold", type=float, default=None,
                        help="camera 2's success score (default: the layout's)")  # fmt: skip
    parser.add_argument("--table", choices=["III", "IV"], default=None,
                        help="run a whole table's conditions")  # fmt: skip
    parser.add_argument("--out", default="runs/converge", help="output folder")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--plot", action="store_true", help="write curve.png")


def main(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from cell.experiments.converge import (
        DESCRIPTORS,
        LEARNERS,
        PRIORS,
        ConvergeOptions,
        plot_curves,
        run_conditions,
        run_converge,
        table_rows,
    )

    base = ConvergeOptions(
        classes=args.classes, lighting=args.lighting, descriptor=args.descriptor,
        prior=args.prior, learner=args.learner, parts=args.parts, repeats=args.repeats,
        motion=args.motion, seed=args.seed, workers=args.workers, out=Path(args.out),
        validation_threshold=args.validation_threshold,
    )  # fmt: skip
    if args.table is None:
        result = run_converge(base, plot=args.plot)
        s = result.summary
        if args.json:
            print(json.dumps(s))
        else:
            print(
                f"[{s['motion']}] {base.label}: parts to 95 % {s['parts_to_95']}, accuracy "
                f"after {s['accuracy_after']}, camera 2 after {s['self_judged_accuracy_after']}, "
                f"true accuracy {s['true_accuracy']:.3f} -> {base.out / 'converge.json'}",
                file=sys.stderr,
            )
        return 0
    columns = DESCRIPTORS if args.table == "III" else LEARNERS
    conditions = {}
    for prior in PRIORS:
        for column in columns:
            changes = {"prior": prior, "out": base.out / f"{prior}-{column}"}
            changes["descriptor" if args.table == "III" else "learner"] = column
            conditions[(prior, column)] = replace(base, **changes)
    # Every condition's repeats share one pool: the table's runs are independent.
    summaries = [r.summary for r in run_conditions(list(conditions.values()))]
    results = dict(zip(conditions, summaries, strict=True))
    rows = table_rows(results)
    table = {
        "table": args.table,
        "classes": args.classes,
        "motion": base.motion,
        "rows": rows,
        "parts_to_95": {f"{p}-{c}": s["parts_to_95"] for (p, c), s in results.items()},
    }
    base.out.mkdir(parents=True, exist_ok=True)
    (base.out / f"table_{args.table}.json").write_text(json.dumps(table, indent=2) + "\n")
    with (base.out / f"table_{args.table}.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    if args.plot:
        plot_curves(base.out / f"table_{args.table}.png",
                    {f"{p}-{c}": s for (p, c), s in results.items()})  # fmt: skip
    if args.json:
        print(json.dumps(table))
    return 0
