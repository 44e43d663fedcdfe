"""The refactoring check: two runs' events compared by (kind, state, part, trigger, outcome)."""

import json

from cell.bench.events_equal import compare, main


def _write(path, events):
    path.write_text("".join(json.dumps(e) + "\n" for e in events))
    return path


def _e(kind, state, part=0, t=0.0, **data):
    return {"t": t, "wall": 0.1, "event": kind, "state": state, "part": part, "data": data}


def test_times_and_figures_may_differ_but_not_the_sequence(tmp_path, capsys):
    base = [_e("spawn", "await_part"), _e("verdict", "validate", success=False, score=0.4),
            _e("part_done", "clear", outcome="success")]  # fmt: skip
    same = [dict(e, t=e["t"] + 1.0, wall=9.0) for e in base]
    same[1]["data"] = {"success": False, "score": 0.41}
    a, b = _write(tmp_path / "a.jsonl", base), _write(tmp_path / "b.jsonl", same)
    assert compare(a, b)["equal"]
    assert main([str(a), str(b)]) == 0
    assert json.loads(capsys.readouterr().out)["equal"] is True
    flipped = [dict(e) for e in base]
    flipped[1] = _e("verdict", "validate", success=True)
    result = compare(a, _write(tmp_path / "c.jsonl", flipped))
    assert not result["equal"] and result["first_difference"] == 1
    shorter = compare(a, _write(tmp_path / "d.jsonl", base[:2]))
    assert not shorter["equal"] and shorter["first_difference"] == 2 and shorter["new"] is None
    assert main([str(a)]) == 2
