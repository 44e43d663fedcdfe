"""Seed 000's convergence experiments (§V, Figs 6-7, Tables III-IV): `cell experiment converge`.

Where it sits: each repeat is one run of the cell (:class:`cell.run.CellRun`) with its own seed
and its own fresh memory, run in a local process pool; this module averages the per-part window
accuracies and writes the curve (CSV, PNG), the parts until 95 % and the accuracy after it.

Motion modes (labelled in every output):

* ``full``: the whole cell: IK, Ruckig trajectories, suction on real contact.
* ``placed``: an experiment-only shortcut. Instead of the arm, the part is put in the commanded
  goal pose (the decided rotation applied to where it lies) just above the place station and
  settles there by physics; camera 2 then judges it as usual. Perception, learning, the arrival
  series and camera 2's verdict are the same as in ``full``. ``cell run`` never does this.

Scoring: every part is scored twice, by ground truth (``true``: the simulator pose against the
part's ``meta.json``, used only here) and by the cell's own verdict (``self``: camera 2). The
window accuracy is over the last 100 parts of the final outcome of each part (a part may take
up to the cell's ``max_attempts`` hypotheses, plus one placement when camera 2 found the last
one right but turned); the first-attempt accuracy and the mean attempts are reported too.

Conditions: ``--prior with`` seeds each repeat's memory with every face relation (one reference
arrival series per stable face, its rotation to the target known from the catalogue); ``without``
starts from an empty memory. ``--learner`` picks the learning approach of Table IV.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from cell.exceptions import CellConfigError

__all__ = [
    "ConvergeOptions",
    "ConvergeResult",
    "parts_to_threshold",
    "run_conditions",
    "run_converge",
    "summarise",
]

WINDOW = 100
THRESHOLD = 0.95
MOTIONS = ("full", "placed")
DESCRIPTORS = ("mln", "sift", "brisk", "orb", "zernike", "histogram")
CLASSES = ("WP1", "WP2", "WP3", "all")
PRIORS = ("with", "without")
LEARNERS = ("mln", "label-spreading", "self-training")


@dataclass
class ConvergeOptions:
    """One experiment condition, run ``repeats`` times.

    Attributes:
        classes: "WP1", "WP2", "WP3" or "all".
        lighting: "controlled" or "uncontrolled".
        descriptor: Perception describer name.
        prior: "with" or "without".
        learner: Learning approach (Table IV).
        parts: Parts per repeat.
        repeats: Independent repeats (seeds ``seed``, ``seed + 1``, ...).
        motion: "full" or "placed".
        seed: First seed.
        workers: Processes in the pool.
        validation_threshold: Camera 2's success score; ``None`` (the default) uses the
            layout's (``urdf/cell.toml``, from ``cell bench verdict``), as ``cell run`` does.
        out: Output folder.
    """

    classes: str = "all"
    lighting: str = "uncontrolled"
    descriptor: str = "mln"
    prior: str = "without"
    learner: str = "mln"
    parts: int = 300
    repeats: int = 1
    motion: str = "placed"
    seed: int = 0
    workers: int = 1
    validation_threshold: float | None = None
    out: Path = Path("runs/converge")

    def __post_init__(self) -> None:
        for name, value, choices in (
            ("--classes", self.classes, CLASSES),
            ("--lighting", self.lighting, ("controlled", "uncontrolled")),
            ("--descriptor", self.descriptor, DESCRIPTORS),
            ("--prior", self.prior, PRIORS),
            ("--learner", self.learner, LEARNERS),
            ("--motion", self.motion, MOTIONS),
        ):
            if value not in choices:
                raise CellConfigError(
                    "invalid experiment option", field=name, value=value, choices=choices
                )
        for name, value in (("--parts", self.parts), ("--repeats", self.repeats),
                            ("--workers", self.workers)):  # fmt: skip
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise CellConfigError("must be an integer >= 1", field=name, value=value)
        threshold = self.validation_threshold
        if threshold is not None and not 0.0 < float(threshold) < 1.0:
            raise CellConfigError(
                "must be in (0, 1)", field="--validation-threshold", value=self.validation_threshold
            )
        self.out = Path(self.out)

    @property
    def label(self) -> str:
        return (
            f"{self.classes}-{self.lighting}-{self.descriptor}-{self.prior}-prior-"
            f"{self.learner}-{self.motion}"
        )


class ConvergeResult(NamedTuple):
    """The averaged result of one condition (the JSON output)."""

    summary: dict
    curve: list[float]


def parts_to_threshold(window: list[float], threshold: float = THRESHOLD) -> int | None:
    """Parts seen when the window accuracy (a full window) first reaches ``threshold``."""
    for n, acc in enumerate(window, start=1):
        if n >= WINDOW and acc >= threshold - 1e-12:
            return n
    return None


def _window(outcomes: list[bool]) -> list[float]:
    out = []
    for n in range(1, len(outcomes) + 1):
        recent = outcomes[max(0, n - WINDOW) : n]
        out.append(sum(recent) / len(recent))
    return out


# ---------------------------------------------------------------------- the prior


def _prior_faces(run) -> list:
    """Every stable face's relation: a reference arrival series and its rotation to the target.

    Used only by ``--prior with`` (the comparison condition): the rotation comes from the
    catalogue (ground truth) by design of that condition.
    """
    from cell.parts import orientation_with_face_down, orientation_with_face_up
    from kinematics.rotations import quat_xyzw_to_matrix
    from learning.rotation import PriorFace

    faces = []
    for pid in run.part_types:
        meta = run.metas[pid]
        B_target = quat_xyzw_to_matrix(orientation_with_face_up(meta, meta.target_face, 0.0))
        for face in meta.stable_faces:
            conv = run.config.conveyor
            quat = orientation_with_face_down(meta, face, 0.3)
            z = conv.top_z + conv.spawn_height + meta.faces[face].distance_m
            run.world.wrap_belt_home()
            body = run.world.spawn_part(pid, (*conv.start_xy, z), quat)
            run.world.wait(run.config.cycle.settle_s)
            frames = _arrival(run)
            _, q_rest = run.world.part_pose(body)
            try:
                obs = run.perception.observe(frames)
            except Exception:  # noqa: BLE001 - a face perception cannot see has no prior entry
                run.world.remove_part(body)
                continue
            B_rest = quat_xyzw_to_matrix(q_rest)
            faces.append(PriorFace(pid, obs.descriptor, B_target @ B_rest.T))
            run.world.remove_part(body)
    return faces


def _arrival(run) -> list:
    w, cfg = run.world, run.config
    n = cfg.camera1_frames
    spacing = cfg.cycle.arrival_spacing
    marks = [w.belt_length - spacing * (n - 1 - k) for k in range(n - 1)]
    frames = []
    w.run_belt()
    for mark in marks:
        while w.belt_position < mark:
            w.step()
        frames.append(w.render(cfg.camera1))
    while w.belt_position < w.belt_length - 1e-4:
        w.step()
    w.stop_belt()
    w.wait(0.15)
    frames.append(w.render(cfg.camera1))
    return frames


# ---------------------------------------------------------------------- one repeat


def _placed_executor(run):
    from cell.experiments.placed import PlacedMotionExecutor

    return PlacedMotionExecutor(run.world, run.config)


def _run_repeat(args: tuple[dict, int]) -> dict:
    options_dict, seed = args
    import cell.services_mln  # noqa: F401 - registers the MLN learners
    from cell.layout import load_cell_config
    from cell.parts import part_ids
    from cell.run import CellRun, RunOptions

    o = ConvergeOptions(**options_dict)
    out = o.out / f"repeat_{seed}"
    memory = out / "memory.sqlite"
    for suffix in ("", "-wal", "-shm"):
        Path(str(memory) + suffix).unlink(missing_ok=True)
    run_options = RunOptions(
        parts=o.parts, seed=seed, out=out, lighting=o.lighting, memory=memory,
        perception=o.descriptor, learning=o.learner,
        part_ids=part_ids(None if o.classes == "all" else o.classes),
    )  # fmt: skip
    # The experiment-only placed mode swaps the cell's motion executor (cell/experiments/placed.py).
    motion = None if o.motion == "full" else _placed_executor
    t0 = time.perf_counter()
    config = load_cell_config()
    if o.validation_threshold is not None:
        config = replace(
            config, cycle=replace(config.cycle, validation_threshold=o.validation_threshold)
        )
    run = CellRun(config, run_options, motion=motion)
    try:
        if o.prior == "with":
            from learning.rotation import seed_memory_with_prior

            faces = _prior_faces(run)
            seed_memory_with_prior(run.learner.memory, run.perception.describer.name, faces)
            run.learner.learner._faces_cache = None
        summary = run.run()
        stats = run.learner.stats() if hasattr(run.learner, "stats") else {}
    finally:
        run.close()
    records = run.records
    return {
        "seed": seed,
        "true": [bool(r["true_success"]) for r in records],
        "self": [bool(r["self_judged_success"]) for r in records],
        "first_true": [bool(r["true_success"] and r["attempts"] == 1) for r in records],
        "part_class": [str(r["truth"].get("part_type", "?")).split(".")[0] for r in records],
        "attempts": [int(r["attempts"]) for r in records],
        "wall_s": time.perf_counter() - t0,
        "sim_s": summary["sim_time_s"],
        "fault": summary["fault"],
        "memory": stats,
    }


def summarise(options: ConvergeOptions, repeats: list[dict]) -> ConvergeResult:
    """Average the repeats: curves, parts until 95 %, accuracies after convergence."""
    n = min(len(r["true"]) for r in repeats)
    windows = [_window(r["true"][:n]) for r in repeats]
    curve = [float(np.mean([w[i] for w in windows])) for i in range(n)]
    self_windows = [_window(r["self"][:n]) for r in repeats]
    self_curve = [float(np.mean([w[i] for w in self_windows])) for i in range(n)]
    first_windows = [_window(r["first_true"][:n]) for r in repeats]
    first_curve = [float(np.mean([w[i] for w in first_windows])) for i in range(n)]
    per_repeat = []
    for r, w in zip(repeats, windows, strict=True):
        k = parts_to_threshold(w)
        after_true = r["true"][k:n] if k is not None else []
        after_self = r["self"][k:n] if k is not None else []
        per_repeat.append({
            "seed": r["seed"], "parts_to_95": k,
            "accuracy_after": float(np.mean(after_true)) if after_true else None,
            "self_judged_accuracy_after": float(np.mean(after_self)) if after_self else None,
            "true_accuracy": float(np.mean(r["true"][:n])),
            "first_attempt_accuracy": float(np.mean(r["first_true"][:n])),
            "self_judged_accuracy": float(np.mean(r["self"][:n])),
            "wall_s": r["wall_s"], "fault": r["fault"], "memory": r["memory"],
        })  # fmt: skip
    k = parts_to_threshold(curve)
    by_class: dict[str, list[bool]] = {}
    for r in repeats:
        for c, ok in zip(r.get("part_class", []), r["true"], strict=False):
            by_class.setdefault(c, []).append(ok)

    def mean_of(key):
        vals = [p[key] for p in per_repeat if p[key] is not None]
        return float(np.mean(vals)) if vals else None

    summary = {
        "motion": options.motion,
        "condition": {k2: str(v) for k2, v in asdict(options).items() if k2 != "out"},
        "window": WINDOW,
        "threshold": THRESHOLD,
        "parts": n,
        "repeats": len(repeats),
        "parts_to_95": k,
        "parts_to_95_per_repeat": [p["parts_to_95"] for p in per_repeat],
        "accuracy_after": mean_of("accuracy_after"),
        "self_judged_accuracy_after": mean_of("self_judged_accuracy_after"),
        "true_accuracy": mean_of("true_accuracy"),
        "first_attempt_accuracy": mean_of("first_attempt_accuracy"),
        "self_judged_accuracy": mean_of("self_judged_accuracy"),
        "final_window_accuracy": curve[-1] if curve else None,
        "mean_attempts": float(np.mean([np.mean(r["attempts"][:n]) for r in repeats])),
        "true_accuracy_by_class": {c: float(np.mean(v)) for c, v in sorted(by_class.items())},
        "per_repeat": per_repeat,
        "curve": curve,
        "self_judged_curve": self_curve,
        "first_attempt_curve": first_curve,
    }
    return ConvergeResult(summary, curve)


def run_converge(options: ConvergeOptions, plot: bool = False, progress=None) -> ConvergeResult:
    """Run every repeat of one condition (a process pool when ``workers > 1``) and write
    ``converge.json``, ``curve.csv`` and (``plot``) ``curve.png`` into ``options.out``."""
    return run_conditions([options], plot=plot)[0]


def run_conditions(conditions: Sequence[ConvergeOptions], plot: bool = False
                   ) -> list[ConvergeResult]:  # fmt: skip
    """Run several conditions' repeats in one process pool (the first condition's
    ``workers``): a table's conditions are independent, so the pool is kept full across them
    instead of waiting for each condition's last repeat. Each condition's outputs are written
    into its own ``out`` as soon as its last repeat is in, so a long table that is stopped keeps
    the conditions it finished."""
    jobs = []
    for c, options in enumerate(conditions):
        options.out.mkdir(parents=True, exist_ok=True)
        od = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(options).items()}
        jobs += [((c, i), (od, options.seed + i)) for i in range(options.repeats)]
    done: list[list] = [[None] * o.repeats for o in conditions]
    results: list[ConvergeResult | None] = [None] * len(conditions)

    def finished(c: int, i: int, repeat: dict) -> None:
        done[c][i] = repeat
        if all(r is not None for r in done[c]):
            results[c] = summarise(conditions[c], done[c])
            write_outputs(conditions[c].out, conditions[c].label, results[c].summary, plot)

    workers = min(conditions[0].workers, len(jobs), os.cpu_count() or 1)
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(_run_repeat, job): where for where, job in jobs}
            for future in as_completed(futures):
                finished(*futures[future], future.result())
    else:
        for where, job in jobs:
            finished(*where, _run_repeat(job))
    return results


def write_outputs(out: Path, label: str, summary: dict, plot: bool) -> None:
    (out / "converge.json").write_text(json.dumps(summary, indent=2) + "\n")
    with (out / "curve.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["part", "window_accuracy_true", "window_accuracy_self",
                    "window_accuracy_first_attempt", "motion"])  # fmt: skip
        curves = (summary["curve"], summary["self_judged_curve"], summary["first_attempt_curve"])
        for i, (a, b, c) in enumerate(zip(*curves, strict=True)):
            w.writerow([i + 1, f"{a:.4f}", f"{b:.4f}", f"{c:.4f}", summary["motion"]])
    if plot:
        plot_curves(out / "curve.png", {f"{label} ({summary['motion']})": summary})


def plot_curves(path: Path, curves: dict[str, dict]) -> None:
    """Window accuracy against parts seen (seed 000 Figs 6-7), one line per condition."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, s in curves.items():
        x = np.arange(1, len(s["curve"]) + 1)
        ax.plot(x, s["curve"], label=f"{name}: true")
        ax.plot(x, s["self_judged_curve"], "--", alpha=0.6, label=f"{name}: camera 2")
    ax.axhline(THRESHOLD, color="grey", lw=0.8)
    ax.set_xlabel("parts seen")
    ax.set_ylabel(f"window accuracy (last {WINDOW} parts)")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# A table's figures per condition: the outcome, and how the descriptor or learner shows in it
# (the cycle's retries lift every condition's outcome; the first placement is the learner's own).
TABLE_KEYS = (
    "true_accuracy",
    "accuracy_after",
    "first_attempt_accuracy",
    "mean_attempts",
    "parts_to_95",
)


def table_rows(results: dict[tuple[str, str], dict[str, Any]]) -> list[dict]:
    """Flatten ``{(prior, column): summary}`` into CSV/JSON rows, one per condition, with the
    figures of :data:`TABLE_KEYS`."""
    rows = []
    for (prior, column), s in sorted(results.items()):
        row: dict[str, Any] = {"prior": prior, "column": column}
        for key in TABLE_KEYS:
            v = s.get(key)
            row[key] = round(v, 4) if isinstance(v, float) else v
        row["motion"] = s["motion"]
        rows.append(row)
    return rows


def _finite(v) -> bool:
    return v is not None and math.isfinite(v)
