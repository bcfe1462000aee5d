"""Whole trials reproduce the trajectories recorded before the navigation speed-ups (issue 13).

Each case hashes every tick's true pose, velocity, pose estimate and command (see
``tests/nav_golden.py``); one different bit anywhere in a trial fails the test. The suite runs
two whole trials (the autonomy route with AMCL, the human-operator MI trial); ``python
tests/nav_golden.py`` checks all eight recorded cases.
"""

from __future__ import annotations

import nav_golden
import pytest

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("case", nav_golden.FAST_CASES)
def test_trial_trajectory_is_bit_identical_to_the_golden(case: str) -> None:
    want = nav_golden.load()[case]
    got = nav_golden.run_case(case)
    assert {k: got[k] for k in want if k != "sha256"} == {k: v for k, v in want.items()
                                                          if k != "sha256"}
    assert got["sha256"] == want["sha256"]
