"""Shared control (FOLLOWUPS.md section 6): the blend, the VFH+ turn-rate law, the avoider on a
scan, and the shared LOA in a Trial on a shipped arena."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocu_server.arena import load_arena
from ocu_server.geometry import Twist2D
from ocu_server.nav.vfh import Vfh, blend, turn_rate_deg_s
from ocu_server.switching import Loa, LoaMux
from ocu_server.trial import OperatorInput, Trial, TrialConfig


def test_blend_worked_examples() -> None:
    assert blend(0.3, 0.4, 0.2, 0.5) == pytest.approx((0.3, 0.3))
    assert blend(0.0, 0.0, 0.2, 0.5) == (0.0, 0.0)  # stick released: the avoider never drives
    assert blend(0.3, 0.4, 0.2, 0.7) == pytest.approx((0.3, 0.34))  # adaptive alpha 1 - 0.3


@pytest.mark.parametrize(("theta", "deg_s"), [(120.0, 16.0), (30.0, -32.0), (90.0, 0.0),
                                              (200.0, 40.0), (300.0, -40.0), (0.0, -40.0)])
def test_vfh_turn_rate_law(theta: float, deg_s: float) -> None:
    assert turn_rate_deg_s(theta) == deg_s
    assert math.radians(turn_rate_deg_s(120.0)) == pytest.approx(0.279, abs=1e-3)


ANGLES = np.radians(np.arange(-135.0, 135.001, 0.25))


def test_vfh_free_space_goes_straight_and_wall_turns_away() -> None:
    v = Vfh()
    assert v.update(np.full(ANGLES.size, 30.0), ANGLES, 30.0, 0.2) == 0.0
    assert v.picked_deg == 90.0
    wall = np.full(ANGLES.size, 30.0)
    wall[np.abs(np.degrees(ANGLES)) < 25.0] = 1.0
    w = Vfh()
    rates = [w.update(wall, ANGLES, 30.0, 0.2) for _ in range(3)]
    assert rates[-1] != 0.0 and w.picked_deg is not None and w.picked_deg != 90.0


def test_vfh_too_close_blocks_and_turns_on_the_spot() -> None:
    v = Vfh()
    close = np.full(ANGLES.size, 30.0)
    close[np.abs(np.degrees(ANGLES)) < 10.0] = 0.3  # inside R + safety (0.5 m)
    assert v.update(close, ANGLES, 30.0, 0.2) == pytest.approx(math.radians(40.0))
    assert v.blocked


def test_mux_shared_selects_the_blended_command_and_toggle_leaves_it() -> None:
    mux = LoaMux("mi")
    assert mux.request(Loa.SHARED, "operator", 0.0).new is Loa.SHARED  # type: ignore[union-attr]
    assert mux.select(Twist2D(0.2, 0.0), Twist2D(0.3, 0.0), Twist2D(0.2, 0.1)) == Twist2D(0, 0)
    assert mux.select(Twist2D(0.2, 0.0), Twist2D(0.3, 0.0), Twist2D(0.2, 0.1)) == Twist2D(0.2, 0.1)
    assert Loa.SHARED.toggled() is Loa.AUTONOMY and Loa.SHARED.code == 3
    assert all(loa.toggled() is not Loa.SHARED for loa in Loa)
    assert LoaMux("ri").request(Loa.SHARED, "operator", 0.0).reason.startswith("mode ri")  # type: ignore[union-attr]


def test_trial_shared_control_avoids_a_wall_and_stops_when_released() -> None:
    office = load_arena("usar_office")
    trial = Trial(office, TrialConfig(mode="hi", switcher="none", localisation="truth"), seed=0)
    trial.step(OperatorInput(loa="shared"))
    assert trial.loa is Loa.SHARED
    # Drive straight (w = 0) down the corridor towards its far wall for 20 s.
    turned = False
    for _ in range(400):
        trial.step(OperatorInput(teleop=Twist2D(0.3, 0.0)))
        st = trial.snapshot()
        if abs(st.cmd.w) > 1e-6:
            turned = True
            assert st.cmd.v == pytest.approx(0.3)  # the operator's speed, unchanged
    assert turned, "the avoider never turned the robot"
    assert trial.body.collisions == 0
    trial.step(OperatorInput(teleop=Twist2D(0.0, 0.0)))
    trial.step()
    assert trial.snapshot().cmd == Twist2D(0.0, 0.0)
    s = trial.summary()
    assert s["time_in_loa_s"]["shared"] > 19.0
