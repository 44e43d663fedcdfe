"""The MLN descriptor: eq. 5-6 weights, matching (eq. 7-8), invariance, serialisation, yaw."""

from __future__ import annotations

import json
import math
import zlib

import _synthetic_faces as synth
import numpy as np
import pytest

from perception.exceptions import InvalidInputError
from perception.mln import MLNDescriptor, relative_yaw
from perception.mln_describer import MLNDescriber
from perception.mln_weights import learn_weights, pseudo_log_likelihood
from perception.segmentation import Background

RED, BLUE, YELLOW, GREEN = (190, 45, 45), (45, 75, 190), (205, 185, 45), (45, 150, 65)
ORANGE, CYAN, PURPLE, LIME = (205, 115, 35), (45, 165, 185), (125, 55, 165), (150, 195, 55)

FACES = {
    "bars": (synth.frame_and_bars(RED, BLUE, YELLOW, GREEN), (0.040, 0.035)),
    "quadrants": (synth.quadrants(RED, BLUE, YELLOW, GREEN), (0.040, 0.035)),
    "corner": (synth.corner_mark(ORANGE, CYAN), (0.035, 0.035)),
    "plain": (synth.plain(PURPLE), (0.030, 0.035)),
    "two_tone": (synth.two_tone(PURPLE, LIME), (0.030, 0.035)),
    "plain_big": (synth.plain(PURPLE), (0.040, 0.035)),
}


@pytest.fixture(scope="module")
def backgrounds():
    return {
        h: Background.fit(synth.empty_frames(4, camera_height=h, noise=2.0))
        for h in (0.27, 0.3, 0.34)
    }


@pytest.fixture(scope="module")
def describer():
    return MLNDescriber()


@pytest.fixture(scope="module")
def gallery(describer, backgrounds):
    rng = np.random.default_rng(3)
    out = {}
    for name, (paint, size) in FACES.items():
        frames = synth.arrival_series(
            paint, size, yaw=float(rng.uniform(-3, 3)), noise=2.0, gains=(0.9, 1.1), rng=rng
        )
        out[name] = describer.describe(frames, backgrounds[0.3])
    return out


# --- weights (eq. 5-6) ---------------------------------------------------------------------------

PAIRS = [((0, 1), (1, 2)), ((1, 2), (2, 3)), ((0, 3),), ((0, 2), (2, 3))]
ATOMS = sorted({p for f in PAIRS for p in f})


def _worlds(rng, k=6):
    return rng.random((k, len(ATOMS))) < 0.6


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    worlds = _worlds(rng)
    w = rng.normal(0, 1, len(PAIRS))
    value, grad = pseudo_log_likelihood(w, PAIRS, worlds, prior_var=2.0)
    h = 1e-6
    numeric = np.array(
        [
            (
                pseudo_log_likelihood(w + h * e, PAIRS, worlds, 2.0)[0]
                - pseudo_log_likelihood(w - h * e, PAIRS, worlds, 2.0)[0]
            )
            / (2 * h)
            for e in np.eye(len(w))
        ]
    )
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-7)
    assert np.isfinite(value)


def test_pll_is_a_sum_of_log_conditionals():
    """Check eq. 5 against brute force: flip each atom and renormalise exp(sum w n)."""
    rng = np.random.default_rng(1)
    worlds = _worlds(rng, 3)
    w = rng.normal(0, 1, len(PAIRS))
    index = {p: j for j, p in enumerate(ATOMS)}

    def energy(x):
        return sum(wi * all(x[index[p]] for p in f) for wi, f in zip(w, PAIRS, strict=True))

    brute = 0.0
    for x in worlds:
        for j in range(len(ATOMS)):
            e = [energy(np.where(np.arange(len(ATOMS)) == j, v, x)) for v in (False, True)]
            brute += e[int(x[j])] - np.logaddexp(e[0], e[1])
    value, _ = pseudo_log_likelihood(w, PAIRS, worlds, prior_var=math.inf)
    assert value == pytest.approx(brute, abs=1e-9)


def test_formula_in_every_frame_weighs_more_than_one_seen_once():
    always, once = ((0, 5), (5, 6)), ((0, 7), (6, 7))
    atoms = sorted({p for f in (always, once) for p in f})
    worlds = np.zeros((6, len(atoms)), bool)
    for k in range(6):
        for p in always:
            worlds[k, atoms.index(p)] = True
    worlds[2, atoms.index((0, 7))] = True
    worlds[2, atoms.index((6, 7))] = True
    w_always, w_once = learn_weights([always, once], worlds)
    assert w_always > w_once
    assert np.isfinite(w_always)


def test_weights_from_a_described_series(gallery):
    d = gallery["bars"]
    by_frames = sorted(d.formulas, key=lambda f: f.frames)
    if by_frames[0].frames < by_frames[-1].frames:
        assert by_frames[-1].weight > by_frames[0].weight
    assert all(np.isfinite(f.weight) for f in d.formulas)


# --- descriptor -----------------------------------------------------------------------------------


def test_fig2b_like_face_has_table_one_structure(gallery):
    d = gallery["bars"]
    keys = {f.label: f.neighbours for f in d.formulas if f.frames == len(d.frames)}
    outer = next(lab for lab, nb in keys.items() if 0 in nb)
    assert len(keys[outer]) == 4  # touches the three bars and the background
    inner = [lab for lab in keys if lab != outer]
    assert len(inner) == 3
    assert sum(len(keys[lab]) == 3 for lab in inner) == 1  # the middle bar touches 1, 3, 4
    ne = gallery["bars"].predicates()
    assert f"ne({outer},0)" in ne


def test_key_atoms_carry_centroids_in_pixels_and_metres(gallery):
    d = gallery["bars"]
    outer = max(d.key_atoms, key=lambda a: a.area_px)
    assert math.hypot(*outer.centroid_m) < 0.002  # the ring is centred on the object
    bars = [a for a in d.key_atoms if a is not outer and math.hypot(*a.centroid_m) > 0.003]
    assert len(bars) == 2  # the side bars (the middle one sits on the centre)
    for a in bars:
        ratio = math.hypot(*a.centroid_px) / max(math.hypot(*a.centroid_m), 1e-9)
        f = 0.5 * 160 / math.tan(math.radians(12.5))
        assert ratio == pytest.approx(f / (0.30 - 0.055), rel=0.05)  # px per metre at the face
    assert len(d.frames) >= 3  # per-frame key atoms are kept


@pytest.mark.parametrize("name", list(FACES))
def test_face_at_another_yaw_distance_and_light_matches_itself_first(
    describer, backgrounds, gallery, name
):
    # A stable seed: str hashes change from one interpreter to the next (PYTHONHASHSEED).
    rng = np.random.default_rng(zlib.crc32(name.encode()) % 1000)
    paint, size = FACES[name]
    for height in (0.27, 0.34):
        frames = synth.arrival_series(
            paint, size, yaw=float(rng.uniform(-3, 3)), camera_height=height,
            noise=2.0, gains=(0.8, 1.3, 1.05), rng=rng,
        )  # fmt: skip
        query = describer.describe(frames, backgrounds[height])
        names = list(gallery)
        ranked = describer.match(query, [gallery[n] for n in names])
        assert names[ranked[0].index] == name
        assert ranked[0].identified
        assert ranked[0].score > ranked[1].score


def test_serialisation_round_trip_through_json(describer, gallery):
    d = gallery["quadrants"]
    text = json.dumps(d.to_dict())
    back = MLNDescriptor.from_dict(json.loads(text))
    assert back.formulas == d.formulas
    assert back.frames == d.frames
    assert back.geometry == d.geometry
    for other in gallery.values():
        assert describer.similarity(back, other) == pytest.approx(describer.similarity(d, other))
    with pytest.raises(InvalidInputError):
        MLNDescriptor.from_dict({"describer": "mln", "formulas": "nonsense"})
    with pytest.raises(InvalidInputError):
        MLNDescriptor.from_dict({"describer": "sift"})


def test_shared_atoms_and_relative_yaw(describer, backgrounds):
    paint, size = FACES["quadrants"]
    ref = describer.describe(synth.arrival_series(paint, size, yaw=0.2), backgrounds[0.3])
    for yaw in (1.3, -2.4, 3.0):
        q = describer.describe(synth.arrival_series(paint, size, yaw=yaw), backgrounds[0.3])
        (m,) = describer.match(q, [ref])
        assert len(m.shared) >= 4
        s = m.shared[0]
        assert math.hypot(*s.centroid_query_m) == pytest.approx(
            math.hypot(*s.centroid_candidate_m), abs=0.001
        )
        est = relative_yaw(q, ref)
        assert not est.ambiguous
        error = (est.yaw_rad - (0.2 - yaw) + math.pi) % (2 * math.pi) - math.pi
        assert abs(error) < 0.05
        assert est.residual_m < 0.002


def test_relative_yaw_falls_back_to_footprint(describer, gallery):
    est = relative_yaw(gallery["plain"], gallery["plain"])
    assert est.ambiguous and est.n_pairs == 0 and est.yaw_rad == pytest.approx(0.0, abs=1e-9)


def test_unidentified_below_threshold_and_co_clusters(backgrounds, gallery):
    strict = MLNDescriber(threshold=1.0)
    query = gallery["bars"]
    others = [gallery[n] for n in ("quadrants", "corner", "plain")]
    assert not any(m.identified for m in strict.match(query, others))
    clusters = strict.co_clusters(query, others)
    assert [c.kl for c in clusters] == sorted(c.kl for c in clusters)
    assert clusters[0].index == 0  # the same four colours: closest predicate distribution
    assert strict.co_clusters(query, [query])[0].kl == pytest.approx(0.0, abs=1e-9)
    assert strict.co_clusters(query, others, max_kl=-1.0) == []


@pytest.mark.parametrize(
    "kwargs",
    [
        {"threshold": 1.5},
        {"palette": "rainbow"},
        {"min_segment_frac": 0.7},
        {"prior_var": 0},
        {"p_unseen": 1.0},
        {"area_sigma": 0},
        {"length_sigma_m": -1},
        {"geometry_weight": -1},
        {"attribute_weight": -1},
        {"colour_tolerance": -1},
        {"merge_tolerance": -1},
        {"orientation_sigma": 0},
        {"square_aspect": 0.5},
    ],
)
def test_constructor_validation(kwargs):
    with pytest.raises(InvalidInputError):
        MLNDescriber(**kwargs)


def test_series_palette_describes_too(backgrounds):
    paint, size = FACES["bars"]
    d = MLNDescriber(palette="series").describe(synth.arrival_series(paint, size), backgrounds[0.3])
    assert (
        d.palette
        != MLNDescriber().describe(synth.arrival_series(paint, size), backgrounds[0.3]).palette
    )
    assert len(d.formulas) >= 4


def test_yaw_against_a_prior_image_without_depth(describer, backgrounds):
    """Camera 2's view against a target image (RGB only, given a flat depth map)."""
    paint, size = FACES["quadrants"]
    target = synth.render_face(paint, size, yaw=0.0)
    target = target._replace(depth_m=np.full_like(target.depth_m, 0.245))
    prior = describer.describe([target], None)
    seen = describer.describe([synth.render_face(paint, size, yaw=0.7)], backgrounds[0.3])
    est = relative_yaw(seen, prior)
    assert abs(est.yaw_rad + 0.7) < 0.05


def test_mln_meets_the_protocols_learning_reads(describer, gallery):
    from perception.base import (
        KeyAtom,
        KeyAtomDescriptor,
        KeyFormula,
        LabelAligner,
        YawEstimator,
        make_describer,
    )

    d = gallery["bars"]
    assert isinstance(d, KeyAtomDescriptor)
    assert all(isinstance(f, KeyFormula) and isinstance(f.atom, KeyAtom) for f in d.formulas)
    assert all(isinstance(a, KeyAtom) for atoms in d.frames for a in atoms)
    assert isinstance(describer, LabelAligner) and isinstance(describer, YawEstimator)
    turned = gallery["bars"]
    assert describer.relative_yaw(d, turned) == relative_yaw(d, turned)
    histogram = make_describer("histogram")
    assert not isinstance(histogram, LabelAligner) and not isinstance(histogram, YawEstimator)


def test_relative_yaw_method_refuses_other_descriptors(describer, gallery):
    with pytest.raises(InvalidInputError, match="reference"):
        describer.relative_yaw(gallery["bars"], object())
