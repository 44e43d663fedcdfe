"""Camera 2's validator without a simulator: its argument checks and the target image's checks
(each names the offending file or value)."""

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from perception.exceptions import InvalidInputError, PerceptionError, TargetImageError
from perception.validation import Validator

K = np.array([[100.0, 0.0, 32.0], [0.0, 100.0, 24.0], [0.0, 0.0, 1.0]])


def _empty():
    return SimpleNamespace(rgb=np.full((48, 64, 3), 90, np.uint8), K=K)


@pytest.mark.parametrize("threshold", [0.0, 1.0, -0.2, 1.5])
def test_threshold_outside_the_unit_interval_is_refused(threshold):
    with pytest.raises(InvalidInputError, match=str(threshold)):
        Validator(_empty(), None, threshold=threshold)


def test_unreadable_target_names_the_file(tmp_path):
    path = tmp_path / "missing.png"
    with pytest.raises(TargetImageError, match="missing.png") as info:
        Validator(_empty(), None).add_target("WPX", path)
    assert isinstance(info.value, PerceptionError) and info.value.path == str(path)


def test_target_of_another_size_or_without_a_part_is_refused(tmp_path):
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(TargetImageError, match=r"small.png.*\(10, 10\)"):
        Validator(_empty(), None).add_target("WPX", small)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), _empty().rgb)
    with pytest.raises(TargetImageError, match="no part"):
        Validator(_empty(), None).add_target("WPX", blank)


def test_a_target_is_prepared_from_its_pixels(tmp_path):
    image = _empty().rgb.copy()
    image[14:34, 12:52] = (200, 40, 40)  # a 40 x 20 px face, long side along image u
    path = tmp_path / "target.png"
    cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    target = Validator(_empty(), None).add_target("WPX", path)
    assert target.mask.sum() == 40 * 20
    assert target.centroid == pytest.approx((31.5, 23.5))
    assert target.size_norm == pytest.approx((0.40, 0.20))  # (pixel spans + 1) / focal length
    assert not target.square
    # Image right (+u) is world -y: the long side lies along world y.
    assert target.yaw_rad == pytest.approx(-np.pi / 2)  # in [-pi/2, pi/2)
