"""The shared heading reference model: linear response, limits, wrapping, sub-steps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexfollow.vehicles.reference import HeadingReference


def test_small_step_follows_the_linear_model_in_closed_form() -> None:
    # ζ = 1: ψ_d / ψ_t = ω³/(s + ω)³, whose step response is
    # 1 − e^(−ωt) (1 + ωt + (ωt)²/2).
    omega, h, step = 0.5, 0.01, math.radians(5.0)
    ref = HeadingReference(omega, 1.0)
    ref.reset(0.0)
    t = np.arange(0.0, 30.0, h)
    got = np.empty_like(t)
    for i in range(t.size):
        got[i] = ref.psi
        ref.step(step, h, rate_max=10.0)
    x = omega * t
    want = 1.0 - np.exp(-x) * (1.0 + x + 0.5 * x * x)
    assert np.max(np.abs(got - step * want)) < 3e-3 * step  # Euler error only


@pytest.mark.parametrize("zeta", [0.6, 1.5])
def test_other_dampings_settle_on_the_target_without_steady_error(zeta: float) -> None:
    ref = HeadingReference(0.5, zeta)
    ref.reset(0.0)
    peak = 0.0
    for _ in range(4000):
        ref.step(0.1, 0.02, rate_max=10.0)
        peak = max(peak, ref.psi)
    assert ref.psi == pytest.approx(0.1, abs=1e-6)
    assert (peak > 0.1 + 1e-4) == (zeta < 1.0)  # only the underdamped model overshoots


def test_rate_and_acceleration_limits_hold() -> None:
    ref = HeadingReference(1.0, 1.0, accel_max=0.05)
    ref.reset(0.0)
    rates, accels = [], []
    for _ in range(2000):
        ref.step(math.radians(170.0), 0.05, rate_max=0.1)
        rates.append(ref.rate)
        accels.append(ref.accel)
    assert max(abs(r) for r in rates) <= 0.1
    assert max(abs(a) for a in accels) <= 0.05
    assert max(rates) == pytest.approx(0.1)  # the limit is reached, not just respected
    assert ref.psi == pytest.approx(math.radians(170.0), abs=1e-3)


def test_turns_the_short_way_across_north_and_keeps_psi_in_range() -> None:
    ref = HeadingReference(0.5)
    ref.reset(math.radians(10.0))
    target = math.radians(350.0)
    for _ in range(4000):
        ref.step(target, 0.05, rate_max=0.2)
        assert 0.0 <= ref.psi < 2.0 * math.pi
        assert ref.rate <= 1e-12  # never to starboard: the short way is to port
    assert ref.psi == pytest.approx(target, abs=1e-4)


def test_one_long_step_equals_its_sub_steps() -> None:
    a, b = HeadingReference(2.0, 0.9), HeadingReference(2.0, 0.9)
    for r in (a, b):
        r.reset(0.3, 0.01)
    a.step(1.2, 0.5, rate_max=1.0)  # ω h = 1 > 0.1: ten sub-steps of 0.05 s
    for _ in range(10):
        b.step(1.2, 0.05, rate_max=1.0)
    assert (a.psi, a.rate, a.accel) == pytest.approx((b.psi, b.rate, b.accel), rel=1e-12)


def test_zero_step_changes_nothing_and_bad_parameters_name_the_field() -> None:
    ref = HeadingReference(0.5)
    ref.reset(1.0, 0.02)
    ref.step(2.0, 0.0, rate_max=1.0)
    assert (ref.psi, ref.rate, ref.accel) == (1.0, 0.02, 0.0)
    with pytest.raises(ValueError, match="omega"):
        HeadingReference(0.0)
    with pytest.raises(ValueError, match="accel_max"):
        HeadingReference(0.5, accel_max=-1.0)
