"""Re-export of :mod:`perception.validation` (camera 2's verdict moved there); removed at merge."""

from perception.validation import Similarity, TargetImage, Validator, Verdict  # noqa: F401
