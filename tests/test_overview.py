"""The overview camera (cell/cycle/overview.py, ``[overview]`` of urdf/cell.toml): a part that
falls where neither station camera looks is found by it, and the reject bins it; a part it sees
in the bin is not picked again."""

import json

from cell.cycle.ports import NullFaultInjector


class _MidDrop(NullFaultInjector):
    """The vacuum fails half way through part 0's transfer: it falls between the stations."""

    def __init__(self, fraction=0.5):
        self.fraction = fraction
        self.struck = False

    def vacuum_fails_at(self, part, motion, leg=""):
        if part.index != 0 or motion.kind != "transfer" or leg or self.struck:
            return None
        self.struck = True
        return int(self.fraction * len(motion.trajectory.t))


def _events(folder):
    return [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]


def _run(tmp_path, config, faults, seed=1):
    from cell.run import CellRun, RunOptions

    run = CellRun(config, RunOptions(out=tmp_path, parts=1, seed=seed), faults=faults)
    try:
        run.run()
    finally:
        run.close()
    return _events(tmp_path)


def test_a_part_dropped_between_the_stations_is_found_by_the_overview_and_binned(tmp_path):
    from cell.layout import load_cell_config

    config = load_cell_config()
    assert config.overview is not None
    events = _run(tmp_path, config, lambda run: _MidDrop(0.35))
    kinds = [e["event"] for e in events]
    assert "dropped" in kinds, kinds
    rejected = next(e["data"] for e in events if e["event"] == "rejected")
    assert rejected["seen_by"] == "overview" and rejected["into_bin"], rejected
    done = next(e["data"] for e in events if e["event"] == "part_done")
    assert not done["lost"], done


def test_without_the_overview_the_same_part_is_lost_unseen(tmp_path):
    import dataclasses

    from cell.layout import load_cell_config

    config = dataclasses.replace(load_cell_config(), overview=None)
    events = _run(tmp_path, config, lambda run: _MidDrop(0.35))
    missing = next(e["data"] for e in events if e["event"] == "part_not_found")
    assert missing["reason"] == "no camera sees the part where it was lost"
    done = next(e["data"] for e in events if e["event"] == "part_done")
    assert done["lost"], done
