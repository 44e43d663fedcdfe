"""Do two runs write the same cycle? Compares two ``events.jsonl`` files.

Used to show that a refactoring of the cycle changes no behaviour: the sequence of (event kind,
state, part, trigger, outcome or success) must be the same; times and figures may differ in
their last digits. Run as ``python -m cell.bench.events_equal BASE.jsonl NEW.jsonl``; prints
one JSON line and exits 1 on the first difference.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def signature(path: Path) -> list[tuple]:
    """One tuple per event: kind, state, part, trigger, outcome, success, into_bin."""
    out = []
    for line in Path(path).read_text().splitlines():
        e = json.loads(line)
        d = e.get("data") or {}
        out.append(
            (
                e["event"],
                e["state"],
                e["part"],
                e.get("trigger"),
                d.get("outcome"),
                d.get("success"),
                d.get("into_bin"),
            )
        )
    return out


def compare(base: Path, new: Path) -> dict:
    a, b = signature(base), signature(new)
    first = next((k for k, (x, y) in enumerate(zip(a, b, strict=False)) if x != y), None)
    if first is None and len(a) != len(b):
        first = min(len(a), len(b))
    return {
        "equal": first is None,
        "events_base": len(a),
        "events_new": len(b),
        "first_difference": first,
        "base": a[first] if first is not None and first < len(a) else None,
        "new": b[first] if first is not None and first < len(b) else None,
    }


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m cell.bench.events_equal BASE.jsonl NEW.jsonl", file=sys.stderr)
        return 2
    result = compare(Path(argv[0]), Path(argv[1]))
    print(json.dumps(result))
    return 0 if result["equal"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
