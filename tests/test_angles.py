"""The one angle-wrapping primitive: (−π, π] in radians and (−180, 180] in degrees."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexfollow.angles import wrap_2pi, wrap_deg, wrap_pi

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(finite)
def test_wrap_pi_lands_in_the_half_open_interval_and_keeps_the_angle(a: float) -> None:
    w = wrap_pi(a)
    assert -math.pi < w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


def test_half_a_turn_reads_plus_pi_and_inside_values_are_exact() -> None:
    assert wrap_pi(math.pi) == math.pi and wrap_pi(-math.pi) == math.pi
    assert wrap_pi(3.0 * math.pi) == pytest.approx(math.pi)
    assert wrap_pi(-1e-300) == -1e-300
    assert list(wrap_deg([180.0, -180.0, 540.0, -90.0, 0.0])) == [180.0, 180.0, 180.0, -90.0, 0.0]


@given(finite)
def test_degrees_and_full_turns_agree_with_radians(a: float) -> None:
    assert math.radians(float(wrap_deg(math.degrees(a)))) == pytest.approx(
        wrap_pi(a), abs=1e-9
    ) or abs(wrap_pi(a)) == pytest.approx(math.pi, abs=1e-9)
    w = wrap_2pi(a)
    assert 0.0 <= w < 2.0 * math.pi
    assert np.isclose(math.sin(w), math.sin(a), atol=1e-9)
