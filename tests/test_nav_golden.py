"""Whole trials reproduce the trajectories recorded before the navigation speed-ups (issue 13).

Each case hashes every tick's true pose, velocity, pose estimate and command (see
``tests/nav_golden.py``); on a platform with a recorded hash one different bit anywhere in a
trial fails the test; on another platform the behaviour summary must match (and a warning says
the bit-level check was not possible there, see ``tests/golden_platform.py``). The suite runs
two whole trials (the autonomy route with AMCL, the human-operator MI trial); ``python
tests/nav_golden.py`` checks all eight recorded cases.
"""

from __future__ import annotations

import warnings

import nav_golden
import pytest
from golden_platform import fingerprint

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("case", nav_golden.FAST_CASES)
def test_trial_trajectory_is_bit_identical_to_the_golden(case: str) -> None:
    want = nav_golden.load()[case]
    got = nav_golden.run_case(case)
    assert nav_golden.summary(got) == nav_golden.summary(want)
    verdict = nav_golden.check(case, got, want)
    if verdict == "unknown platform":  # the behaviour is the same; the bits are not checkable
        warnings.warn(f"{case}: no golden hash of this platform ({fingerprint()}); the "
                      "behaviour summary matched. Record it with tests/nav_golden.py "
                      "--add-platform if no code changed.", stacklevel=1)
        return
    assert verdict == "same", f"{case}: {verdict} (platform {fingerprint()})"
