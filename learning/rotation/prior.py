"""The "with prior" mode of seed 000's comparisons (Tables III and IV): face relations given.

Where it sits: an experiment (:mod:`cell.experiments.converge`) that knows every face of every
part type (it rendered a reference arrival series of each and knows from the catalogue the
rotation that brings it to the target pose) seeds the rotation memory with those relations
before the first part. The learner is then the same :class:`learning.rotation.RotationLearner`:
the descriptor only has to *match* faces; nothing has to be inferred. This is the condition in
which seed 000 compares descriptors as matchers ("relationship of each faces is prior").
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from learning.rotation.memory import RotationMemory

__all__ = ["PriorFace", "seed_memory_with_prior"]


class PriorFace(NamedTuple):
    """One given face relation.

    Attributes:
        part_type: The part type.
        descriptor: The face's descriptor from a reference arrival series.
        R_delta: (3, 3) world rotation from the reference pose to the target pose.
    """

    part_type: str
    descriptor: object
    R_delta: np.ndarray


def seed_memory_with_prior(memory: RotationMemory, describer: str, faces: Iterable[PriorFace]
                           ) -> int:  # fmt: skip
    """Store every given relation as an identified face (D^C) with its Θ; returns how many.

    One transaction: a memory is seeded completely or not at all.
    """
    n = 0
    with memory.transaction():
        for face in faces:
            face_id = memory.add_face(describer, face.descriptor.to_dict())
            memory.record(face_id, face.part_type, np.asarray(face.R_delta, float), True)
            n += 1
    return n
