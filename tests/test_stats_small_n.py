"""Mauchly's test with too few participants (n = 2, k = 3): not estimable, never a crash."""

from __future__ import annotations

import math

import numpy as np

from ocu_server.experiment.stats import rm_anova, sphericity


def test_mauchly_with_two_participants_and_three_conditions_is_not_estimable() -> None:
    y = np.array([[10.0, 12.0, 15.0], [11.0, 14.0, 13.0]])
    sph = sphericity(y)  # the chi-square correction factor is 0 here: used to divide by zero
    assert math.isnan(sph.chi2) and math.isnan(sph.p)
    assert sph.violated()  # not estimable -> the conservative correction
    assert 0.5 <= sph.eps_gg <= 1.0
    a = rm_anova(y)
    assert a.corrected and math.isfinite(a.f)
