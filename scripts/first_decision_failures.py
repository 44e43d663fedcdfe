"""Split a converge repeat's first decisions by cause, from its events.jsonl (scoring only).

Usage: python scripts/first_decision_failures.py RUN_DIR [RUN_DIR ...]
(RUN_DIR is a repeat folder holding events.jsonl, or a converge --out folder of repeats).

Per part: the spawn's ground truth (part type), the first decision (part type, source) and the
first verdict's ground truth (face up, tilt, yaw error modulo symmetry). Causes, in order:
ok, not placed, wrong part type, wrong face (tilt >= 15 deg), yaw 180, yaw 90, other.
Ground truth is read here only to score; nothing flows back into the cell.
"""

from __future__ import annotations

import json
import sys
from collections import Counter, defaultdict
from pathlib import Path

TOL_DEG = 15.0
CAUSES = ("ok", "not placed", "wrong type", "wrong face", "yaw 180", "yaw 90", "other")


def first_decisions(events_path: Path) -> list[dict]:
    parts: dict[int, dict] = {}
    for line in events_path.open():
        e = json.loads(line)
        k, data = e.get("part"), e.get("data", {})
        if k is None:
            continue
        p = parts.setdefault(k, {})
        if e["event"] == "spawn":
            p["truth_type"] = data["truth"]["part_type"]
        elif e["event"] == "decision" and "decision" not in p:
            p["decision"] = data
        elif e["event"] == "verdict" and "verdict" not in p:
            p["verdict"] = data
    return [parts[k] for k in sorted(parts)]


def cause(p: dict) -> str:
    v = p.get("verdict")
    if v is None:
        return "not placed"
    t = v["truth"]
    if t["success"]:
        return "ok"
    if p["decision"]["part_type"] != p["truth_type"]:
        return "wrong type"
    if t["tilt"] >= TOL_DEG:
        return "wrong face"
    if abs(t["yaw_error"] - 180.0) < TOL_DEG:
        return "yaw 180"
    if abs(t["yaw_error"] - 90.0) < TOL_DEG:
        return "yaw 90"
    return "other"


def main(paths: list[str]) -> dict:
    files = []
    for path in map(Path, paths):
        files += (
            [path / "events.jsonl"]
            if (path / "events.jsonl").exists()
            else sorted(path.glob("*/events.jsonl"))
        )
    by_class: dict[str, Counter] = defaultdict(Counter)
    by_source: dict[str, Counter] = defaultdict(Counter)
    by_block: dict[str, Counter] = defaultdict(Counter)
    for f in files:
        for k, p in enumerate(first_decisions(f)):
            if "truth_type" not in p:
                continue
            c = cause(p)
            by_block[f"parts {100 * (k // 100) + 1}-{100 * (k // 100 + 1)}"][c] += 1
            by_class[p["truth_type"].split(".")[0]][c] += 1
            by_class["all"][c] += 1
            src = p.get("decision", {}).get("source", "none")
            by_source[src][c] += 1
    out = {}
    for name, counts in sorted(by_class.items()):
        n = sum(counts.values())
        failures = n - counts["ok"]
        out[name] = {
            "parts": n,
            "first_attempt": round(counts["ok"] / n, 3) if n else None,
            "failures": {c: counts[c] for c in CAUSES[1:] if counts[c]},
            "failure_shares": {
                c: round(counts[c] / failures, 3) for c in CAUSES[1:] if counts[c] and failures
            },
        }
    out["by_source"] = {s: dict(c) for s, c in sorted(by_source.items())}
    out["first_attempt_by_block"] = {
        b: round(c["ok"] / sum(c.values()), 3)
        for b, c in sorted(by_block.items(), key=lambda x: int(x[0].split()[1].split("-")[0]))
    }
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1:]), indent=1))
