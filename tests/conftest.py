"""Test-session settings.

Hypothesis draws the same examples every run (``derandomize``): CI must be reproducible, and a
property that fails does so on every machine. A counterexample a random search once found is
kept as a test of its own (see tests/test_trajectory.py).
"""

from hypothesis import settings

settings.register_profile("reproducible", derandomize=True)
settings.load_profile("reproducible")
