"""``recover``: after a lost track, a missed grip or an aborted regrasp: let go, take away
what was injected, settle, go home; the part is then looked for afresh."""

from __future__ import annotations

from cell.cycle.context import PartContext
from cell.cycle.env import CycleEnv


def on_recover(env: CycleEnv, part: PartContext) -> str:
    env.motion.recover()
    part.recoveries += 1
    return "recovered"
