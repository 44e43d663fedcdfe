"""Table IV's learning approaches, replaced honestly by scikit-learn's semi-supervised learners.

Where it sits: seed 000 compares its learner with LWE, TSVM and WNN. Those are not in
scikit-learn; we compare with two transductive/semi-supervised learners it has, named for what
they are:

* ``label-spreading``: :class:`sklearn.semi_supervised.LabelSpreading` (k-NN kernel);
* ``self-training``: :class:`sklearn.semi_supervised.SelfTrainingClassifier` around a logistic
  regression.

Only the mapping "descriptor -> known face" changes: the labelled samples are the identified
faces D^C (label: the face), the unlabelled ones the unidentified descriptors D^U; the query is
assigned the predicted face when its probability reaches ``min_probability``. The features are a
fixed-length summary of the MLN descriptor (each colour label's share of the object's area over
the arrival series, and the footprint and height). Everything else - the hypothesis space,
inference for unknown faces, camera 2's feedback, the memory - is the MLN learner's, so the
comparison isolates the learning approach as seed 000's Table IV does.
"""

from __future__ import annotations

import math

import numpy as np

from learning.exceptions import RotationInputError
from learning.rotation.inference import RotationLearner

__all__ = ["BASELINE_NAMES", "SemiSupervisedLearner", "descriptor_features"]

BASELINE_NAMES = ("label-spreading", "self-training")
_N_LABELS = 65


def descriptor_features(descriptor) -> np.ndarray:
    """Fixed-length features of an MLN descriptor: label area shares and the box size [cm]."""
    stats = getattr(descriptor, "label_stats", None)
    if stats is None:
        raise RotationInputError(
            f"the Table IV baselines need MLN descriptors, got {type(descriptor).__name__}"
        )
    v = np.zeros(_N_LABELS + 3)
    for label, values in stats.items():
        if 0 <= label < _N_LABELS:
            v[label] = values[0]  # the label's share of the object's area
    g = descriptor.geometry
    height = g.height_m if math.isfinite(g.height_m) else 0.0
    v[_N_LABELS:] = [100 * g.size_m[0], 100 * g.size_m[1], 100 * height]
    return v


class SemiSupervisedLearner(RotationLearner):
    """The MLN learner with a scikit-learn semi-supervised face classifier.

    Args:
        method: One of :data:`BASELINE_NAMES`.
        min_probability: Smallest predicted probability that assigns the query to a face.
        *args, **kwargs: :class:`RotationLearner`'s.
    """

    def __init__(self, method: str, *args, min_probability: float = 0.5, **kwargs) -> None:
        if method not in BASELINE_NAMES:
            raise RotationInputError(
                f"unknown learning approach {method!r}; valid: {', '.join(BASELINE_NAMES)}"
            )
        if not 0.0 < float(min_probability) <= 1.0:
            raise RotationInputError(f"min_probability must be in (0, 1], got {min_probability}")
        super().__init__(*args, **kwargs)
        self.method = method
        self.name = method
        self.min_probability = float(min_probability)

    def _model(self, n_samples: int):
        if self.method == "label-spreading":
            from sklearn.semi_supervised import LabelSpreading

            k = max(1, min(5, n_samples - 1))
            return LabelSpreading(kernel="knn", n_neighbors=k, max_iter=100)
        from sklearn.linear_model import LogisticRegression
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import FunctionTransformer
        from sklearn.semi_supervised import SelfTrainingClassifier

        # The sizes in decimetres, on the scale of the area shares: in centimetres L-BFGS took
        # about 28 times as long on 250 faces (6.1 s against 0.22 s per fit). Measured in
        # `cell experiment converge --learner self-training --prior with`: the same decisions,
        # the first 10 parts in 70 s instead of 150 s.
        scale = np.ones(_N_LABELS + 3)
        scale[_N_LABELS:] = 0.1
        base = make_pipeline(
            FunctionTransformer(lambda X: X * scale), LogisticRegression(max_iter=300)
        )
        return SelfTrainingClassifier(base, threshold=0.75)

    def match_memory(self, descriptor, top: int = 3) -> list[tuple]:
        faces, descs = self._stored()
        known = [i for i, f in enumerate(faces) if f.part_type is not None]
        if not known:
            return []
        X = np.array([descriptor_features(d) for d in descs] + [descriptor_features(descriptor)])
        y = np.full(len(X), -1)
        for i in known:
            y[i] = faces[i].id
        classes = sorted(set(y[y >= 0].tolist()))
        if len(classes) < 2:
            # One labelled face: nothing to spread between; the nearest-sample rule decides.
            i = known[0]
            d = float(np.linalg.norm(X[i] - X[-1]))
            return [(faces[i], descs[i], 1.0)] if d < 0.5 else []
        model = self._model(len(X))
        model.fit(X, y)
        proba = model.predict_proba(X[-1:])[0]
        order = np.argsort(-proba)[:top]
        by_id = {f.id: (f, descs[i]) for i, f in enumerate(faces)}
        out = []
        for j in order:
            face_id = int(model.classes_[j])
            if proba[j] >= self.min_probability and face_id in by_id:
                f, d = by_id[face_id]
                out.append((f, d, float(proba[j])))
        return out
