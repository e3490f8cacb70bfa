"""sfdeploy.units: each boundary conversion against a known value, and back again."""

import math

import numpy as np
import pytest
import torch

from sfdeploy import units as U

PAIRS = [  # (SI -> other, other -> SI, an SI value, the same in the other unit)
    (U.rad_to_deg, U.deg_to_rad, math.pi / 2, 90.0),
    (U.mps2_to_g, U.g_to_mps2, 9.81, 1.0),
    (U.fraction_to_pwm, U.pwm_to_fraction, 0.5, 32768.0),
    (U.rad_s_to_rpm, U.rpm_to_rad_s, 2 * math.pi, 60.0),
    (U.volts_to_millivolts, U.millivolts_to_volts, 4.2, 4200.0),
    (U.seconds_to_milliseconds, U.milliseconds_to_seconds, 0.01, 10.0),
    (U.seconds_to_microseconds, U.microseconds_to_seconds, 0.01, 10000.0),
]


@pytest.mark.parametrize("there, back, si, other", PAIRS, ids=[p[0].__name__ for p in PAIRS])
def test_conversions_both_ways(there, back, si, other):
    assert there(si) == pytest.approx(other, rel=1e-12)
    assert back(other) == pytest.approx(si, rel=1e-12)
    x = torch.tensor([0.0, si, -2.5 * si], dtype=torch.float64)  # floats, numpy and torch alike
    assert torch.allclose(back(there(x)), x, rtol=1e-12, atol=0.0)
    assert np.allclose(back(there(x.numpy())), x.numpy(), rtol=1e-12, atol=0.0)


def test_one_way_display_conversions():
    assert U.newtons_to_millinewtons(0.0123) == pytest.approx(12.3)
    assert U.kilograms_to_grams(0.0347) == pytest.approx(34.7)
    assert U.seconds_to_minutes(90.0) == pytest.approx(1.5)
    assert U.grams_to_newtons(1000.0) == pytest.approx(9.81)
    assert U.milli_to_si((1000, -250)) == (1.0, -0.25)
