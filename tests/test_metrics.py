"""Formation metrics: analytic cases on hand-built results, and one real run."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from flexfollow import Follower, Formation, Gains, Limits
from flexfollow.guidance import Phase
from flexfollow.metrics import (
    Quantity,
    bearing_error,
    bearing_error_series,
    closest_approach,
    control_effort,
    course_alignment,
    default_window,
    distance_error,
    first_assembly_time,
    formation_error,
    intercept_time,
    legs,
    physical_bound,
    reference_changes,
    separation,
    settled_time,
    speed_steadiness,
    summarize,
    wrap_deg,
)
from flexfollow.sim.leaders import WaypointRoute
from flexfollow.sim.world import Body, FormationChange, SimResult, VehicleTrack, World
from flexfollow.vehicles.usv import otter

# ----------------------------------------------------------------- hand-built results


def _track(
    name: str,
    position: np.ndarray,
    velocity: np.ndarray | None = None,
    *,
    time: np.ndarray,
    leader: str | None = None,
    error: np.ndarray | None = None,
    phase: np.ndarray | None = None,
    reference: np.ndarray | None = None,
    command: np.ndarray | None = None,
    equilibrium: np.ndarray | None = None,
) -> VehicleTrack:
    n = time.size
    nan3 = np.full((n, 3), np.nan)
    if velocity is None:
        velocity = np.gradient(position, time, axis=0)
    return VehicleTrack(
        name=name,
        position=position,
        velocity=velocity,
        heading=np.arctan2(velocity[:, 1], velocity[:, 0]),
        yaw_rate=np.zeros(n),
        command=nan3 if command is None else command,
        status=np.full(n, -1 if leader is None else 0, dtype=np.int8),
        error=nan3 if error is None else error,
        lookahead=np.full(n, np.nan),
        equilibrium=nan3 if equilibrium is None else equilibrium,
        formation_vector=nan3,
        phase=np.full(n, -1, dtype=np.int8) if phase is None else phase.astype(np.int8),
        reference=nan3 if reference is None else reference,
        leg=np.full(n, -1, dtype=np.int16),
        state=np.zeros((n, 0)),
        actuator=np.zeros((n, 0)),
        state_names=(),
        actuator_names=(),
        leader=leader,
    )


def _result(time: np.ndarray, *tracks: VehicleTrack) -> SimResult:
    return SimResult(
        time=time,
        dt=float(time[1] - time[0]),
        names=tuple(t.name for t in tracks),
        tracks=tracks,
        link_counters={},
    )


def _times(duration: float, dt: float) -> np.ndarray:
    return np.arange(round(duration / dt) + 1) * dt


def _reference(time: np.ndarray, d: np.ndarray | float, psi: np.ndarray | float) -> np.ndarray:
    ref = np.zeros((time.size, 3))
    ref[:, 0], ref[:, 1] = d, psi
    ref[-1] = np.nan  # like the world: no controller call at the last sample
    return ref


def _pair(
    time: np.ndarray,
    dist: np.ndarray | float,
    bearing: np.ndarray | float,
    ref: np.ndarray,
    *,
    leader_velocity: tuple[float, float, float] = (1.0, 0.0, 0.0),
    **follower: np.ndarray,
) -> SimResult:
    """Leader in straight motion from the origin; follower at ``dist`` on ``bearing``
    [deg] relative to the leader's course."""
    v = np.asarray(leader_velocity)
    lead_pos = time[:, None] * v
    course = math.atan2(v[1], v[0])
    ang = course + np.radians(np.broadcast_to(bearing, time.shape))
    d = np.broadcast_to(dist, time.shape)
    pos = lead_pos + np.stack([d * np.cos(ang), d * np.sin(ang), np.zeros_like(d)], axis=1)
    lead = _track("leader", lead_pos, np.broadcast_to(v, lead_pos.shape).copy(), time=time)
    foll = _track("follower", pos, time=time, leader="leader", reference=ref, **follower)
    return _result(time, lead, foll)


def _piecewise(tau: np.ndarray, knots: list[tuple[float, float]]) -> np.ndarray:
    xs, ys = zip(*knots, strict=True)
    return np.interp(tau, xs, ys)


# ----------------------------------------------------------------- step responses


def test_piecewise_step_has_exact_overshoot_crossings_and_settling() -> None:
    # D: 30 → 50 at t = 10 (Δ = 20, band max(1 m, 5 %) = 1 m), then 50 → 40 at t = 70.
    t = _times(100.0, 0.1)
    d_ref = np.where(t < 10.0 - 1e-9, 30.0, np.where(t < 70.0 - 1e-9, 50.0, 40.0))
    tau = t - 10.0
    # e/Δ: −1 → +0.2 (overshoot 20 %) → −0.1 (undershoot) → 0, then a ripple inside the band.
    shape = _piecewise(tau, [(0, -1.0), (10, 0.2), (20, -0.1), (30, 0.0)])
    ripple = np.where(tau > 30.0, 0.02 * np.sin(tau), 0.0)
    dist = np.where(t < 10.0, 30.0, np.where(t < 70.0, 50.0 + 20.0 * (shape + ripple), 40.0))
    r = _pair(t, dist, 90.0, _reference(t, d_ref, 90.0))
    first, second = reference_changes(r, "follower")
    assert first.quantity is Quantity.DISTANCE
    assert (first.before, first.after, first.step, first.band) == (30.0, 50.0, 20.0, 1.0)
    assert first.time == pytest.approx(10.0) and first.end == pytest.approx(69.9)
    assert first.overshoot == pytest.approx(20.0, abs=1e-9)
    assert first.crossings == 2  # over, then under; the ripple stays inside the band
    # |e| = 0.05 Δ on the last leg at τ = 25.
    assert first.settling_time == pytest.approx(25.0, abs=1e-9)
    assert first.settled
    # The second change is an ideal step: nothing to measure.
    assert second.step == -10.0 and second.overshoot == 0.0 and second.crossings == 0
    assert second.settling_time == 0.0


def test_second_order_step_overshoot_matches_theory() -> None:
    zeta, omega = 0.4, 0.5
    wd = omega * math.sqrt(1.0 - zeta * zeta)
    t = _times(80.0, 0.01)
    tau = np.clip(t - 1.0, 0.0, None)
    y = 1.0 - np.exp(-zeta * omega * tau) * (
        np.cos(wd * tau) + zeta / math.sqrt(1.0 - zeta * zeta) * np.sin(wd * tau)
    )
    d_ref = np.where(t < 1.0 - 1e-9, 30.0, 50.0)
    r = _pair(t, 30.0 + 20.0 * y, 270.0, _reference(t, d_ref, 270.0))
    (change,) = reference_changes(r, "follower")
    expected = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))  # 25.4 %
    assert change.overshoot == pytest.approx(expected, abs=0.01)
    # Peaks: +25.4 %, −6.4 % (outside the 5 % band), +1.6 % (inside): two crossings.
    assert change.crossings == 2
    # It settles between the second peak (2π/ω_d) and the third (3π/ω_d).
    assert change.settling_time is not None
    assert 2.0 * math.pi / wd < change.settling_time < 3.0 * math.pi / wd


@pytest.mark.parametrize(("amplitude", "crossings", "settled"), [(5.0, 10, False), (0.5, 0, True)])
def test_sinusoidal_oscillation_is_counted(amplitude: float, crossings: int, settled: bool) -> None:
    period = 20.0
    t = _times(5.0 + 5.0 * period, 0.05)
    d_ref = np.where(t < 5.0 - 1e-9, 30.0, 50.0)
    dist = np.where(t < 5.0, 30.0, 50.0 + amplitude * np.cos(2 * np.pi * (t - 5.0) / period))
    (change,) = reference_changes(r := _pair(t, dist, 90.0, _reference(t, d_ref, 90.0)), "follower")
    assert change.crossings == crossings
    assert change.settled is settled
    assert (change.settling_time is None) is (not settled)
    assert change.overshoot == pytest.approx(100.0 * amplitude / 20.0, rel=1e-6)
    assert r["follower"].reference[-1, 0] != r["follower"].reference[-1, 0]  # NaN tail handled


def test_bearing_step_across_north_is_measured_the_short_way() -> None:
    # Ψ: 350° → 20° is a +30° step (band max(2°, 1.5°) = 2°).
    t = _times(60.0, 0.05)
    psi_ref = np.where(t < 5.0 - 1e-9, 350.0, 20.0)
    e = _piecewise(t - 5.0, [(0, -30.0), (10, 3.0), (20, 0.0)])
    psi = np.where(t < 5.0, 350.0, 20.0 + e) % 360.0
    r = _pair(t, 40.0, psi, _reference(t, 40.0, psi_ref))
    (change,) = reference_changes(r, "follower")
    assert change.quantity is Quantity.BEARING
    assert change.step == pytest.approx(30.0)
    assert change.overshoot == pytest.approx(10.0, abs=1e-6)
    assert change.crossings == 1
    assert change.settling_time == pytest.approx(10.0 + 10.0 / 3.0, abs=1e-6)


# ----------------------------------------------------------------- errors over windows


def test_constant_offsets_give_their_rms_and_windows_select() -> None:
    t = _times(100.0, 0.1)
    offset = np.where(t < 50.0, 1.5, 3.0)
    r = _pair(t, 30.0 + offset, 93.0, _reference(t, 30.0, 90.0))
    early = distance_error(r, "follower", window=(0.0, 40.0))
    assert early.rms == pytest.approx(1.5) and early.mean == pytest.approx(1.5)
    assert early.max_abs == pytest.approx(1.5) and early.samples == 401
    assert distance_error(r, "follower", window=(60.0, 80.0)).rms == pytest.approx(3.0)
    b = bearing_error(r, "follower")
    assert b.rms == pytest.approx(3.0) and b.samples == t.size  # the last sample keeps Ψ
    # Alternating ±2 m: RMS 2, mean 0.
    alt = _pair(t, 30.0 + 2.0 * (-1.0) ** np.arange(t.size), 90.0, _reference(t, 30.0, 90.0))
    s = distance_error(alt, "follower")
    assert s.rms == pytest.approx(2.0) and s.mean == pytest.approx(0.0, abs=0.01)


def test_formation_error_is_measured_from_the_true_leader() -> None:
    t = _times(20.0, 0.1)
    in_f = t >= 10.0
    offset = np.where(in_f, 0.5, 10.0)  # radially outside the slot at 30 m, Ψ = 90°
    # The controller's own l says 0 everywhere: a metric must not believe it.
    own = np.zeros((t.size, 3))
    phase = np.where(in_f, Phase.FORMATION, Phase.ASSEMBLY)
    r = _pair(t, 30.0 + offset, 90.0, _reference(t, 30.0, 90.0), error=own, phase=phase)
    s = formation_error(r, "follower", window=(10.0, 20.0))
    assert s.rms == pytest.approx(0.5) and s.max_abs == pytest.approx(0.5)
    assert s.samples == int(in_f.sum()) - 1  # the NaN last sample does not count
    assert formation_error(r, "follower").max_abs == pytest.approx(10.0)
    assert formation_error(r, "follower", phase=Phase.FORMATION).max_abs == pytest.approx(0.5)
    assert formation_error(r, "follower", window=(0.0, 5.0)).rms == pytest.approx(10.0)
    empty = _pair(t, 30.0, 90.0, np.full((t.size, 3), np.nan))
    assert formation_error(empty, "follower").rms is None


def test_error_vector_takes_another_frame_when_asked() -> None:
    """``course`` replaces the held course over ground: the same course gives the
    same error, the opposite course moves the slot through the leader, 2 D away."""
    from flexfollow.metrics import error_vector, held_course

    t = _times(10.0, 0.1)
    r = _pair(t, 30.0, 90.0, _reference(t, 30.0, 90.0))
    own = error_vector(r, "follower")
    same = error_vector(r, "follower", course=held_course(r["leader"].velocity))
    assert np.array_equal(own, same, equal_nan=True)
    flipped = error_vector(r, "follower", course=np.full(t.size, math.pi))
    ok = np.isfinite(own[:, 0])
    assert np.allclose(np.linalg.norm(flipped[ok] - own[ok], axis=1), 60.0)


def test_horizontal_distance_uses_d_cos_phi() -> None:
    t = _times(10.0, 0.5)
    D, phi = 20.0, 30.0
    lead = _track("leader", np.zeros((t.size, 3)), np.tile([1.0, 0, 0], (t.size, 1)), time=t)
    # Follower starboard at the right horizontal range, 2 m lower than E.
    pos = np.tile(
        [0.0, D * math.cos(math.radians(phi)), -D * math.sin(math.radians(phi)) + 2], (t.size, 1)
    )
    ref = _reference(t, D, 90.0)
    ref[:-1, 2] = phi
    foll = _track(
        "f", pos, np.tile([1.0, 0, 0], (t.size, 1)), time=t, leader="leader", reference=ref
    )
    r = _result(t, lead, foll)
    assert distance_error(r, "f", horizontal=True).max_abs == pytest.approx(0.0, abs=1e-12)
    three_d = math.hypot(D * math.cos(math.radians(phi)), D * math.sin(math.radians(phi)) - 2) - D
    assert distance_error(r, "f").mean == pytest.approx(three_d)


@pytest.mark.parametrize(("reference", "actual", "error"), [(358.0, 2.0, 4.0), (2.0, 358.0, -4.0)])
def test_bearing_error_wraps_around_north(reference: float, actual: float, error: float) -> None:
    t = _times(5.0, 0.5)
    r = _pair(t, 30.0, actual, _reference(t, 30.0, reference))
    np.testing.assert_allclose(bearing_error_series(r, "follower"), error, atol=1e-9)
    assert bearing_error(r, "follower").max_abs == pytest.approx(abs(error))
    # the one interval, (−180, 180]: half a turn reads +180 (flexfollow.angles)
    assert wrap_deg(180.0) == 180.0 and wrap_deg(-180.0) == 180.0 and wrap_deg(-190.0) == 170.0


def test_course_alignment_wraps_and_skips_standstill() -> None:
    t = _times(10.0, 0.1)
    n = t.size
    lc, fc = math.radians(355.0), math.radians(5.0)
    lv = np.tile([math.cos(lc), math.sin(lc), 0.0], (n, 1))
    fv = np.tile([2 * math.cos(fc), 2 * math.sin(fc), 0.0], (n, 1))
    fv[:10] = 0.0  # standing still: no course
    lead = _track("leader", np.cumsum(lv, axis=0), lv, time=t)
    foll = _track(
        "f", np.cumsum(fv, axis=0), fv, time=t, leader="leader", phase=np.full(n, Phase.FORMATION)
    )
    s = course_alignment(_result(t, lead, foll), "f")
    assert s.mean == pytest.approx(10.0) and s.max_abs == pytest.approx(10.0)
    assert s.samples == n - 10


def test_speed_steadiness_of_a_sinusoidal_speed() -> None:
    t = _times(100.0, 0.01)
    n = t.size
    a, period = 0.1, 10.0
    speed = 1.5 + a * np.sin(2 * np.pi * t / period)
    v = np.zeros((n, 3))
    v[:, 0] = speed
    lead = _track("leader", np.zeros((n, 3)), np.tile([1.5, 0, 0], (n, 1)), time=t)
    foll = _track("f", np.zeros((n, 3)), v, time=t, leader="leader", phase=np.full(n, 2))
    s = speed_steadiness(_result(t, lead, foll), "f")
    assert s.mean == pytest.approx(1.5, abs=1e-4)
    assert s.std == pytest.approx(a / math.sqrt(2.0), rel=1e-3)
    assert s.max_rate == pytest.approx(a * 2 * np.pi / period, rel=1e-3)


def test_control_effort_of_a_velocity_ramp() -> None:
    t = _times(10.0, 0.1)
    n = t.size
    cmd = np.zeros((n, 3))
    cmd[:, 1] = -0.3 * t  # |ν̇| = 0.3 m/s²
    cmd[-1] = np.nan
    lead = _track("leader", np.zeros((n, 3)), np.tile([1.0, 0, 0], (n, 1)), time=t)
    foll = _track("f", np.zeros((n, 3)), np.zeros((n, 3)), time=t, leader="leader", command=cmd)
    e = control_effort(_result(t, lead, foll), "f")
    assert e.mean_acceleration == pytest.approx(0.3)
    assert e.mean_speed == pytest.approx(0.3 * t[:-1].mean())
    assert e.samples == n - 1


# ----------------------------------------------------------------- separation


def test_separation_of_two_crossing_lines_is_closed_form() -> None:
    t = _times(80.0, 0.3)  # the closest approach falls between samples
    n = t.size
    va, vb = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, -0.25])
    pa, pb0 = t[:, None] * va, np.array([50.0, -30.0, 5.0])
    pb = pb0 + t[:, None] * vb
    far = np.tile([1000.0, 1000.0, 0.0], (n, 1))
    r = _result(
        t,
        _track("a", pa, np.tile(va, (n, 1)), time=t),
        _track("b", pb, np.tile(vb, (n, 1)), time=t),
        _track("c", far, np.zeros((n, 3)), time=t),
    )
    p, v = pb0, vb - va
    t3 = -(p @ v) / (v @ v)
    d3 = float(np.linalg.norm(p + v * t3))
    t2 = -(p[:2] @ v[:2]) / (v[:2] @ v[:2])
    d2 = float(np.linalg.norm(p[:2] + v[:2] * t2))
    sep = separation(r)
    assert (sep.closest.a, sep.closest.b) == ("a", "b")
    assert sep.closest.distance == pytest.approx(d3, abs=1e-9)
    assert sep.closest.time == pytest.approx(t3, abs=1e-9)
    assert sep.horizontal.distance == pytest.approx(d2, abs=1e-9)
    assert sep.horizontal.time == pytest.approx(t2, abs=1e-9)
    assert np.linalg.norm(pb - pa, axis=1).min() > d3 + 1e-4  # sampling alone would miss it
    assert closest_approach(r, "c", "a").distance > 900.0
    # A window after the crossing: the closest is at its start.
    late = closest_approach(r, "a", "b", window=(60.0, 80.0))
    assert late.time == pytest.approx(60.0) and late.distance > d3 + 5.0
    with pytest.raises(ValueError, match="at least two bodies"):
        separation(r, names=["a"])


# ----------------------------------------------------------------- physical bound


def test_intercept_time_solves_the_quadratic() -> None:
    # |p + v t| = u t with p = (30, 40, 0), v = (1.5, 0, 0), u = 3:
    # −6.75 t² + 90 t + 2500 = 0 → t = (90 + √75600) / 13.5.
    t = intercept_time([30.0, 40.0, 0.0], [1.5, 0.0, 0.0], 3.0)
    assert t == pytest.approx((90.0 + math.sqrt(75600.0)) / 13.5)
    assert t is not None and math.hypot(30.0 + 1.5 * t, 40.0) == pytest.approx(3.0 * t)
    # Slower than E, E coming towards the follower: |100 − 2t| = t → t = 100/3 first.
    assert intercept_time([100.0, 0, 0], [-2.0, 0, 0], 1.0) == pytest.approx(100.0 / 3.0)
    assert intercept_time([100.0, 0, 0], [-1.0, 0, 0], 1.0) == pytest.approx(50.0)  # u = |v|
    assert intercept_time([100.0, 0, 0], [2.0, 0, 0], 1.0) is None  # running away
    assert intercept_time([0.0, 100.0, 0], [2.0, 0, 0], 1.0) is None  # passes by too fast
    assert intercept_time([0.0, 0, 0], [2.0, 0, 0], 1.0) == 0.0


def test_physical_bound_from_a_result_moves_e_back_to_the_start() -> None:
    t = _times(60.0, 0.1)
    n = t.size
    v = np.array([1.5, 0.0, 0.0])
    lead_pos = t[:, None] * v
    e0 = np.array([-20.0, 30.0, 0.0])
    eq = e0 + lead_pos
    eq[:5] = np.nan  # the first leader report arrived at t = 0.5 s
    lead = _track("leader", lead_pos, np.tile(v, (n, 1)), time=t)
    foll = _track(
        "f", np.tile([-50.0, -10.0, 0.0], (n, 1)), np.zeros((n, 3)), time=t, leader="leader",
        equilibrium=eq,
    )  # fmt: skip
    r = _result(t, lead, foll)
    expected = intercept_time(e0 - np.array([-50.0, -10.0, 0.0]), v, 3.0)
    assert expected is not None and expected > 0
    assert physical_bound(r, "f", 3.0) == pytest.approx(expected)
    assert physical_bound(r, "f", 1.0) is None  # slower than the leader, E ahead


# ----------------------------------------------------------------- assembly time


def _decay(l0: float, tau: float, d_ref: float, spike_at: float | None = None) -> SimResult:
    """The follower sits radially outside its slot by l0·e^(−t/τ): true error = that."""
    t = _times(60.0, 0.05)
    offset = l0 * np.exp(-t / tau)
    if spike_at is not None:
        offset[np.abs(t - spike_at) < 0.01] = 5.0
    return _pair(t, d_ref + offset, 90.0, _reference(t, d_ref, 90.0))


def test_settled_time_of_an_exponential_decay() -> None:
    l0, tau = 20.0, 10.0
    r = _decay(l0, tau, 10.0)  # default ε = max(1, 0.5) = 1 m
    assert settled_time(r, "follower") == pytest.approx(tau * math.log(l0 / 1.0), abs=1e-3)
    assert settled_time(r, "follower", eps=4.0) == pytest.approx(tau * math.log(5.0), abs=1e-3)
    assert settled_time(r, "follower", window=(5.0, 60.0)) == pytest.approx(
        tau * math.log(20.0) - 5.0, abs=1e-3
    )
    # Default ε from D: 40 m → 2 m.
    assert settled_time(_decay(l0, tau, 40.0), "follower") == pytest.approx(
        tau * math.log(10.0), abs=1e-3
    )
    # A later excursion restarts it; never settling gives None; already in gives 0.
    spiked = settled_time(_decay(l0, tau, 10.0, spike_at=45.0), "follower")
    assert spiked is not None and 45.0 < spiked < 45.06
    assert settled_time(r, "follower", eps=0.01) is None
    assert settled_time(r, "follower", eps=25.0) == 0.0


def test_first_assembly_is_the_first_entry_not_the_last() -> None:
    l0, tau = 20.0, 10.0
    r = _decay(l0, tau, 10.0)
    want = tau * math.log(l0 / 1.0)
    assert first_assembly_time(r, "follower") == pytest.approx(want, abs=1e-3)
    assert first_assembly_time(r, "follower", window=(5.0, 60.0)) == pytest.approx(
        want - 5.0, abs=1e-3
    )
    # A later excursion does not move it (it does move the settled time).
    spiked = _decay(l0, tau, 10.0, spike_at=45.0)
    assert first_assembly_time(spiked, "follower") == pytest.approx(want, abs=1e-3)
    settled = settled_time(spiked, "follower")
    assert settled is not None and settled > 45.0
    assert first_assembly_time(r, "follower", eps=0.01) is None
    assert first_assembly_time(r, "follower", eps=25.0) == 0.0


# ----------------------------------------------------------------- summary


def test_summary_is_json_safe_with_none_for_missing() -> None:
    r = _decay(20.0, 10.0, 10.0)
    m = summarize(r, "follower")
    assert m.leader == "leader" and m.physical_bound is None and m.assembly_ratio is None
    d = m.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert json.loads(text)["physical_bound"] is None
    assert d["assembly_time"] == pytest.approx(10.0 * math.log(20.0), abs=1e-3)
    assert d["settled_time"] == pytest.approx(10.0 * math.log(20.0), abs=1e-3)
    # After the assembly: the decay's tail, all below ε_f = 1 m; p95 below the max.
    fe = d["formation_error"]
    assert fe["max_abs"] is not None and fe["max_abs"] <= 1.0
    assert fe["p95"] is not None and fe["p95"] < fe["max_abs"]
    # The share of the window within tolerance [%]: the samples after the assembly.
    share = 100.0 * (60.0 - 10.0 * math.log(20.0)) / 60.0
    assert d["time_in_formation"] == pytest.approx(share, abs=0.2)
    assert isinstance(d["reference_changes"], list)
    with pytest.raises(ValueError, match="no leader"):
        summarize(r, "leader")
    with pytest.raises(ValueError, match="window"):
        formation_error(r, "follower", window=(5.0, 1.0))


def test_real_otter_pair_gives_plausible_metrics() -> None:
    speed, u_max = 1.5, 3.0
    route = WaypointRoute(np.array([[0.0, 0.0], [100_000.0, 0.0]]), speed, 20.0, 10.0)
    follower = Follower(Formation(30.0, 135.0), Gains.paper(), Limits(u_max), planar=True)
    change = FormationChange(Formation(45.0, 135.0), time=150.0)
    r = World(
        [
            Body("leader", otter(), route, speed=speed),
            Body("follower", otter(0.3), follower, position=[-45.0, 24.0, 0.0],
                 leader="leader", schedule=(change,)),
        ]
    ).run(300.0)  # fmt: skip
    m = summarize(r, "follower", u_max=u_max)
    assert m.assembly_time is not None and 0.0 < m.assembly_time < 150.0
    assert m.physical_bound is not None and m.physical_bound > 0.0
    assert m.assembly_ratio is not None and m.assembly_ratio >= 1.0
    assert m.time_in_formation is not None and m.time_in_formation > 50.0
    assert not m.vertical_counts and m.window == (0.0, 300.0)
    first, second = m.legs  # cut at the reference change
    assert first.end < 150.0 <= second.start and second.reference == (45.0, 135.0, 0.0)
    assert second.assembly_time is not None and 0.0 < second.assembly_time < 150.0
    # After the assembly, the D step (30 → 45 m) is part of the window: its
    # 15 m transient bounds the max; the RMS stays small.
    assert m.formation_error.max_abs is not None and m.formation_error.max_abs <= 15.5
    assert m.formation_error.rms is not None and m.formation_error.rms < 5.0
    assert m.distance_error.rms is not None and m.distance_error.rms < 5.0  # the step included
    assert m.speed.mean == pytest.approx(speed, abs=0.1)
    (step,) = m.reference_changes
    assert step.quantity is Quantity.DISTANCE and step.step == 15.0
    assert step.settled and step.settling_time is not None and step.settling_time < 150.0
    closest = separation(r, window=m.window).horizontal
    assert m.leader_distance is not None
    assert (closest.distance, closest.time) == (m.leader_distance.distance, m.leader_distance.time)
    assert 25.0 < m.leader_distance.distance < 31.0  # it never cut inside the formation
    json.dumps(m.to_dict(), allow_nan=False)


def test_a_planar_follower_over_a_submerged_leader_is_judged_horizontally() -> None:
    # The USV-over-AUV case: slot D = 0 overhead, the leader 30 m down.
    t = _times(100.0, 0.1)
    n = t.size
    lead_pos = np.column_stack([1.5 * t, np.zeros(n), np.full(n, 30.0)])
    wobble = 0.5 * np.sin(t / 7.0)
    pos = np.column_stack([1.5 * t, wobble, np.zeros(n)])
    lead = _track("auv", lead_pos, np.tile([1.5, 0.0, 0.0], (n, 1)), time=t)
    usv = _track("usv", pos, time=t, leader="auv", reference=_reference(t, 0.0, 0.0))
    usv = dataclasses.replace(usv, planar=True)
    r = _result(t, lead, usv)
    m = summarize(r, "usv", u_max=3.0)
    assert not m.vertical_counts and m.assembly_time == 0.0
    assert m.formation_error.max_abs is not None and m.formation_error.max_abs <= 0.5 + 1e-9
    assert m.vertical_error.mean == pytest.approx(30.0)  # reported, not counted
    # D = 0: the distance error is the horizontal error (it also counts the final sample).
    assert m.distance_error.samples == m.horizontal_error.samples + 1
    assert m.distance_error.rms == pytest.approx(m.horizontal_error.rms, rel=1e-3)
    assert m.bearing_error.samples == 0 and m.bearing_error.rms is None  # overhead: no bearing
    assert m.leader_distance is not None and m.leader_distance.distance < 0.01  # horizontal
    assert m.assembly_ratio is None  # started in its slot: nothing to assemble
    # The same follower, not planar, is 30 m off its (3-D) slot.
    m3 = summarize(_result(t, lead, dataclasses.replace(usv, planar=False)), "usv")
    assert m3.vertical_counts and m3.assembly_time is None
    assert m3.formation_error.rms == pytest.approx(30.0, abs=0.01)


def test_the_default_window_ends_when_the_leader_stops_for_good() -> None:
    t = _times(100.0, 0.1)
    n = t.size
    speed = np.where(t < 60.0, 1.0, 0.0)
    lead_pos = np.column_stack([np.minimum(t, 60.0), np.zeros(n), np.zeros(n)])
    lead_vel = np.column_stack([speed, np.zeros(n), np.zeros(n)])
    # The follower holds 10 m abeam until the leader stops, then closes in to 2 m.
    y = np.where(t < 60.0, 10.0, np.maximum(2.0, 10.0 - (t - 60.0)))
    pos = np.column_stack([lead_pos[:, 0], y, np.zeros(n)])
    lead = _track("leader", lead_pos, lead_vel, time=t)
    foll = _track("follower", pos, time=t, leader="leader", reference=_reference(t, 10.0, 90.0))
    r = _result(t, lead, foll)
    w = default_window(r, "follower")
    assert w[0] == 0.0 and w[1] == pytest.approx(59.9)
    m = summarize(r, "follower")
    assert m.window == w and m.formation_error.max_abs is not None
    assert m.formation_error.max_abs < 1e-9
    assert m.leader_distance is not None and m.leader_distance.distance == pytest.approx(10.0)
    # Over the whole run the parked leader's last 40 s dominate.
    whole = summarize(r, "follower", window=(0.0, 100.0))
    assert whole.leader_distance is not None and whole.leader_distance.distance < 2.1
    assert whole.formation_error.max_abs is not None and whole.formation_error.max_abs > 7.0


def test_legs_cut_at_reference_changes_and_leader_legs() -> None:
    t = _times(90.0, 0.1)
    ref = _reference(t, np.where(t < 30.0, 10.0, 20.0), 90.0)
    dist = np.where(t < 30.0, 10.0, 20.0 - 10.0 * np.exp(-(t - 30.0) / 3.0))
    r = _pair(t, dist, 90.0, ref)
    lead = r["leader"]
    leg = np.where(t < 60.0, 0, 1).astype(np.int16)
    leg[-1] = -1
    r = _result(t, dataclasses.replace(lead, leg=leg), r["follower"])
    a, b, c = legs(r, "follower")
    assert (a.start, a.reference, a.leader_leg) == (0.0, (10.0, 90.0, 0.0), 0)
    assert b.start == pytest.approx(30.0) and b.reference == (20.0, 90.0, 0.0)
    assert c.start == pytest.approx(60.0) and c.leader_leg == 1
    assert a.assembly_time == 0.0 and a.time_in_formation == 100.0
    # 10 m off decaying with τ = 3 s into ε = 1 m: 3 ln 10 s.
    assert b.assembly_time == pytest.approx(3.0 * math.log(10.0), abs=0.02)
    assert b.error.max_abs is not None and b.error.max_abs <= 1.0
