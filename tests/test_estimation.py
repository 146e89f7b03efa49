"""The leader-state estimator: convergence, consistency, a matrix-KF cross-check,
latency compensation, every verdict, the gate, and the configuration checks.

Every random run is seeded. Bounds are stated next to the figure measured when
the test was written, so a regression shows as a clear margin violation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexfollow import EstimatorConfig, LeaderEstimator, LeaderMeasurement, MeasurementVerdict
from flexfollow.estimation import LeaderEstimate

V = MeasurementVerdict
CFG = EstimatorConfig()


def _chi2_band(dof: int, z: float = 3.29) -> tuple[float, float]:
    """Two-sided ≈99.9 % band of a χ²(dof) variable (Wilson-Hilferty, exact to <1 % here)."""
    c = 2.0 / (9.0 * dof)
    return (
        dof * (1.0 - c - z * math.sqrt(c)) ** 3,
        dof * (1.0 - c + z * math.sqrt(c)) ** 3,
    )


def _estimate(est: LeaderEstimator, t: float) -> LeaderEstimate:
    e = est.predict(t)
    assert e is not None
    return e


def _count(est: LeaderEstimator, **expected: int) -> None:
    """Every verdict's count equals ``expected`` (absent names: 0)."""
    want = {v: expected.get(v.name, 0) for v in V}
    assert dict(est.counts) == want


# -- convergence on a noisy constant-velocity track ---------------------------


@pytest.mark.parametrize(
    ("q", "with_velocity", "pos_bound", "vel_bound"),
    [
        # Bounds ≈ 1.2 × the mean errors measured at writing (seed 11; seeds 1-4
        # within ±10 %): |Δp| 1.67 m, |Δv| 0.76 m/s | 1.09 m, 0.42 m/s (q = 0.5);
        # 1.13 m, 0.18 m/s | 1.03 m, 0.18 m/s (q = 0.01, tuned to a CV leader).
        pytest.param(0.5, False, 2.0, 0.95, id="default-q-position-only"),
        pytest.param(0.5, True, 1.35, 0.52, id="default-q-position+velocity"),
        pytest.param(0.01, False, 1.4, 0.25, id="low-q-position-only"),
        pytest.param(0.01, True, 1.3, 0.25, id="low-q-position+velocity"),
    ],
)
def test_converges_on_noisy_constant_velocity_track(
    q: float, with_velocity: bool, pos_bound: float, vel_bound: float
) -> None:
    rng = np.random.default_rng(11)
    p0, v = np.array([100.0, -40.0, 3.0]), np.array([3.0, -2.0, 0.4])
    est = LeaderEstimator(EstimatorConfig(process_noise=q))
    pos_err, vel_err, raw_err = [], [], []
    for k in range(150):
        t = float(k)
        truth = p0 + v * t
        z = truth + rng.normal(0.0, CFG.position_std, 3)
        z_v = v + rng.normal(0.0, CFG.velocity_std, 3) if with_velocity else None
        verdict = est.add(LeaderMeasurement(t, z, z_v))
        assert verdict is (V.INITIALISED if k == 0 else V.ACCEPTED)
        if k >= 30:  # after N = 30 samples (1 Hz)
            e = _estimate(est, t)
            pos_err.append(e.position - truth)
            vel_err.append(e.velocity - v)
            raw_err.append(np.linalg.norm(z - truth))
    pos_norm = np.linalg.norm(pos_err, axis=1)
    vel_norm = np.linalg.norm(vel_err, axis=1)
    assert np.mean(pos_norm) < pos_bound
    assert np.mean(vel_norm) < vel_bound
    assert np.mean(pos_norm) < 0.8 * np.mean(raw_err)  # better than the raw reports (2.4 m)
    # The reported std is honest for a CV leader: the per-axis RMS error is at
    # most the 1-σ reported (the filter allows for manoeuvres this leader never
    # makes), and not absurdly below it.
    e = _estimate(est, 149.0)
    rms_p = float(np.sqrt(np.mean(np.square(pos_err))))
    rms_v = float(np.sqrt(np.mean(np.square(vel_err))))
    assert 0.5 * e.position_std < rms_p < 1.1 * e.position_std
    assert 0.3 * e.velocity_std < rms_v < 1.1 * e.velocity_std


@pytest.mark.parametrize("with_velocity", [False, True], ids=["position-only", "position+velocity"])
def test_reported_std_is_consistent(with_velocity: bool) -> None:
    """NEES over seeded Monte-Carlo runs lies in the χ² band.

    The truth is drawn from the filter's own model (continuous white-noise
    acceleration with q = ``process_noise``, exact discretisation), so an
    honest filter's normalised errors are χ²(3) per run and axis set, and the
    sum over M independent runs is χ²(3M). The initial truth velocity is drawn
    from the filter's own prior (0 ± ``initial_velocity_std`` for position-only
    starts). A wrong Q, F or covariance update leaves the band.
    """
    rng = np.random.default_rng(2024)
    q, tau = CFG.process_noise, 0.5
    qd = q * np.array([[tau**3 / 3.0, tau**2 / 2.0], [tau**2 / 2.0, tau]])
    chol = np.linalg.cholesky(qd)
    runs, steps = 120, 40
    nees_p = nees_v = 0.0
    for _ in range(runs):
        est = LeaderEstimator()
        p = rng.uniform(-100.0, 100.0, 3)
        v = rng.normal(0.0, CFG.velocity_std if with_velocity else CFG.initial_velocity_std, 3)
        for k in range(steps):
            if k:
                w = chol @ rng.standard_normal((2, 3))  # (2, 3): [Δp; Δv] per axis
                p, v = p + tau * v + w[0], v + w[1]
            z_v = v + rng.normal(0.0, CFG.velocity_std, 3) if with_velocity else None
            verdict = est.add(
                LeaderMeasurement(k * tau, p + rng.normal(0.0, CFG.position_std, 3), z_v)
            )
            assert verdict in (V.INITIALISED, V.ACCEPTED)
        e = _estimate(est, (steps - 1) * tau)
        nees_p += float(np.sum(((e.position - p) / e.position_std) ** 2))
        nees_v += float(np.sum(((e.velocity - v) / e.velocity_std) ** 2))
    lo, hi = _chi2_band(3 * runs)
    assert lo < nees_p < hi, (nees_p / runs, lo / runs, hi / runs)
    assert lo < nees_v < hi, (nees_v / runs, lo / runs, hi / runs)


# -- analytic cross-check against a hand-written 6-state matrix KF ------------


class _MatrixKF:
    """The module docstring's model as plain numpy matrices, all three axes at once."""

    def __init__(self, m: LeaderMeasurement, cfg: EstimatorConfig) -> None:
        self.cfg = cfg
        sp = m.position_std or cfg.position_std
        if m.velocity is None:
            v0, sv = np.zeros(3), cfg.initial_velocity_std
        else:
            v0, sv = m.velocity, m.velocity_std or cfg.velocity_std
        self.x = np.concatenate([m.position, v0])
        self.P = np.diag([sp**2] * 3 + [sv**2] * 3)
        self.t = m.stamp

    @staticmethod
    def _fq(tau: float, q: float) -> tuple[np.ndarray, np.ndarray]:
        eye, zero = np.eye(3), np.zeros((3, 3))
        f = np.block([[eye, tau * eye], [zero, eye]])
        qm = q * np.block(
            [[tau**3 / 3.0 * eye, tau**2 / 2.0 * eye], [tau**2 / 2.0 * eye, tau * eye]]
        )
        return f, qm

    def predicted(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        f, qm = self._fq(t - self.t, self.cfg.process_noise)
        return f @ self.x, f @ self.P @ f.T + qm

    def update(self, m: LeaderMeasurement) -> None:
        x, p = self.predicted(m.stamp)
        sp = m.position_std or self.cfg.position_std
        if m.velocity is None:
            h = np.hstack([np.eye(3), np.zeros((3, 3))])
            z, r = m.position, sp**2 * np.eye(3)
        else:
            sv = m.velocity_std or self.cfg.velocity_std
            h = np.eye(6)
            z, r = np.concatenate([m.position, m.velocity]), np.diag([sp**2] * 3 + [sv**2] * 3)
        s = h @ p @ h.T + r
        k = p @ h.T @ np.linalg.inv(s)
        self.x = x + k @ (z - h @ x)
        self.P = (np.eye(6) - k @ h) @ p
        self.t = m.stamp


@pytest.mark.parametrize("first_has_velocity", [False, True])
def test_matches_matrix_kalman_filter(first_has_velocity: bool) -> None:
    rng = np.random.default_rng(7)
    cfg = EstimatorConfig(process_noise=0.8, position_std=2.0, velocity_std=0.4)
    est = LeaderEstimator(cfg)
    t, p0, v = 0.0, np.array([10.0, 20.0, -5.0]), np.array([2.0, 1.0, -0.3])
    reports = []
    for k in range(25):
        t += float(rng.uniform(0.05, 1.5))  # irregular intervals
        with_v = (k == 0 and first_has_velocity) or (k > 0 and rng.random() < 0.5)
        stds = rng.uniform(0.5, 3.0, 2) if rng.random() < 0.5 else (None, None)
        reports.append(
            LeaderMeasurement(
                t,
                p0 + v * t + rng.normal(0.0, 1.0, 3),
                v + rng.normal(0.0, 0.2, 3) if with_v else None,
                position_std=None if stds[0] is None else float(stds[0]),
                velocity_std=None if stds[1] is None else float(stds[1]),
            )
        )
    ref = _MatrixKF(reports[0], cfg)
    assert est.add(reports[0]) is V.INITIALISED
    for m in reports[1:]:
        assert est.add(m) is V.ACCEPTED
        ref.update(m)
        # The filter's state at the stamp, and predicted 0.7 s beyond it.
        for t_ctl in (m.stamp, m.stamp + 0.7):
            x, pm = ref.predicted(t_ctl)
            e = _estimate(est, t_ctl)
            np.testing.assert_allclose(e.position, x[:3], rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(e.velocity, x[3:], rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(e.position_std**2, np.diag(pm)[:3], rtol=1e-9)
            np.testing.assert_allclose(e.velocity_std**2, np.diag(pm)[3:], rtol=1e-9)
            assert e.age == pytest.approx(t_ctl - m.stamp)
            assert e.stamp == m.stamp


def test_one_position_step_by_hand() -> None:
    """One update written out in scalars: P0 = diag(σp², σv0²), τ = 1, H = [1, 0]."""
    cfg = EstimatorConfig(process_noise=0.5, position_std=1.0, initial_velocity_std=2.0)
    est = LeaderEstimator(cfg)
    est.add(LeaderMeasurement(0.0, [0.0, 0.0, 0.0]))
    # Predicted: P_pp = 1 + 4 + 0.5/3, P_pv = 4 + 0.25, P_vv = 4 + 0.5; S = P_pp + 1.
    ppp, ppv, pvv = 1.0 + 4.0 + 0.5 / 3.0, 4.25, 4.5
    s = ppp + 1.0
    assert est.add(LeaderMeasurement(1.0, [3.0, 0.0, 0.0])) is V.ACCEPTED
    e = _estimate(est, 1.0)
    np.testing.assert_allclose(e.position, [3.0 * ppp / s, 0.0, 0.0], rtol=1e-12)
    np.testing.assert_allclose(e.velocity, [3.0 * ppv / s, 0.0, 0.0], rtol=1e-12)
    assert e.position_std**2 == pytest.approx(ppp - ppp * ppp / s, rel=1e-12)
    assert e.velocity_std**2 == pytest.approx(pvv - ppv * ppv / s, rel=1e-12)


# -- latency compensation ------------------------------------------------------


def test_prediction_removes_the_lag_of_a_delayed_feed() -> None:
    """Reports arrive 0.5 s after their stamp; the estimate is predicted to the control time."""
    rng = np.random.default_rng(5)
    v = np.array([6.0, 5.0, 0.0])  # 7.8 m/s: uncompensated lag |v|·0.5 s = 3.9 m
    latency, dt = 0.5, 0.1
    est = LeaderEstimator(EstimatorConfig(position_std=0.5))
    compensated, stale = [], []
    for k in range(600):
        t = k * dt
        stamp = t - latency
        if stamp >= 0.0:
            est.add(LeaderMeasurement(stamp, v * stamp + rng.normal(0.0, 0.5, 3)))
        if t >= 20.0:
            truth = v * t
            compensated.append(_estimate(est, t).position - truth)
            stale.append(_estimate(est, stamp).position - truth)  # what a plain filter gives
    lag = float(np.linalg.norm(v)) * latency
    stale_err = float(np.mean(np.linalg.norm(stale, axis=1)))
    comp_err = float(np.mean(np.linalg.norm(compensated, axis=1)))
    bias = float(np.linalg.norm(np.mean(compensated, axis=0)))
    # measured: stale 3.89 m (= the lag), compensated 0.55 m mean error (the
    # filter's own noise, σ_p = 0.5 m per axis), 0.06 m bias
    assert stale_err == pytest.approx(lag, rel=0.1)  # the test setup really lags
    assert comp_err < 0.2 * lag
    assert bias < 0.05 * lag


def test_predict_before_first_report_and_backwards() -> None:
    est = LeaderEstimator()
    assert est.predict(5.0) is None
    est.add(LeaderMeasurement(10.0, [1.0, 2.0, 3.0], [1.0, 0.0, 0.0]))
    back = _estimate(est, 8.0)
    np.testing.assert_allclose(back.position, [-1.0, 2.0, 3.0])
    assert back.age == -2.0
    assert back.position_std == pytest.approx(CFG.position_std)  # covariance kept at the stamp
    with pytest.raises(ValueError, match="predict: t"):
        est.predict(math.nan)


# -- verdicts and counters -------------------------------------------------------


def _m(stamp: float, x: float = 0.0, **kw: object) -> LeaderMeasurement:
    return LeaderMeasurement(stamp, [x, 0.0, 0.0], **kw)  # type: ignore[arg-type]


def test_first_report_initialises_and_then_accepts() -> None:
    est = LeaderEstimator()
    assert not est.initialised and est.stamp is None
    assert est.add(_m(0.0)) is V.INITIALISED
    assert est.initialised and est.stamp == 0.0
    assert est.add(_m(1.0, 1.0)) is V.ACCEPTED
    assert est.stamp == 1.0
    _count(est, INITIALISED=1, ACCEPTED=1)


def test_out_of_order_and_duplicate_are_ignored() -> None:
    est = LeaderEstimator()
    est.add(_m(0.0))
    est.add(_m(2.0, 2.0))
    before = _estimate(est, 2.0)
    assert est.add(_m(1.0, 50.0)) is V.OUT_OF_ORDER
    assert est.add(_m(2.0, 50.0)) is V.DUPLICATE
    assert est.add(_m(1.5, -50.0)) is V.OUT_OF_ORDER
    after = _estimate(est, 2.0)
    np.testing.assert_array_equal(after.position, before.position)
    assert after.position_std == before.position_std and est.stamp == 2.0
    _count(est, INITIALISED=1, ACCEPTED=1, OUT_OF_ORDER=2, DUPLICATE=1)


@pytest.mark.parametrize(
    "bad",
    [
        pytest.param(LeaderMeasurement(math.nan, [1.0, 0.0, 0.0]), id="nan-stamp"),
        pytest.param(LeaderMeasurement(math.inf, [1.0, 0.0, 0.0]), id="inf-stamp"),
        pytest.param(LeaderMeasurement(1.0, [math.nan, 0.0, 0.0]), id="nan-position"),
        pytest.param(LeaderMeasurement(1.0, [0.0, -math.inf, 0.0]), id="inf-position"),
        pytest.param(LeaderMeasurement(1.0, [0.0] * 3, [0.0, math.nan, 0.0]), id="nan-velocity"),
        pytest.param(LeaderMeasurement(1.0, [0.0] * 3, position_std=-1.0), id="negative-std"),
        pytest.param(LeaderMeasurement(1.0, [0.0] * 3, position_std=0.0), id="zero-std"),
        pytest.param(
            LeaderMeasurement(1.0, [0.0] * 3, [0.0] * 3, velocity_std=math.nan), id="nan-vel-std"
        ),
        pytest.param(LeaderMeasurement(1.0, [0.0] * 3, heading=math.inf), id="inf-heading"),
        # finite, but σ² under/overflows: would break the filter's arithmetic
        pytest.param(LeaderMeasurement(1.0, [0.0] * 3, position_std=1e-200), id="tiny-std"),
        pytest.param(
            LeaderMeasurement(1.0, [0.0] * 3, [0.0] * 3, velocity_std=1e200), id="huge-std"
        ),
    ],
)
def test_non_finite_reports_are_refused(bad: LeaderMeasurement) -> None:
    est = LeaderEstimator()
    assert est.add(bad) is V.NON_FINITE  # also before initialisation
    assert not est.initialised
    est.add(_m(0.0))
    est.add(_m(0.5, 0.5))
    before = _estimate(est, 0.5)
    assert est.add(bad) is V.NON_FINITE
    after = _estimate(est, 0.5)
    np.testing.assert_array_equal(after.position, before.position)
    assert est.stamp == 0.5
    _count(est, INITIALISED=1, ACCEPTED=1, NON_FINITE=2)


def test_a_very_accurate_feed_keeps_the_covariance_valid() -> None:
    """σ_p = 1 mm, σ_v = 1e-8 m/s (a simulator feed): P − KP must not go negative.

    Before the fix P_vv became −2e-16 and ``predict`` raised a math domain error.
    """
    est = LeaderEstimator()
    est.add(LeaderMeasurement(0.0, [0.0] * 3, [1.0, 0.0, 0.0]))
    for k in range(1, 6):
        m = LeaderMeasurement(
            float(k), [float(k), 0.0, 0.0], [1.0, 0.0, 0.0], position_std=1e-3, velocity_std=1e-8
        )
        assert est.add(m) is V.ACCEPTED
        for t in (float(k), k + 0.5):
            e = _estimate(est, t)
            assert math.isfinite(e.position_std) and e.position_std >= 0.0
            assert math.isfinite(e.velocity_std) and e.velocity_std >= 0.0
            np.testing.assert_allclose(e.position, [t, 0.0, 0.0], atol=1e-6)


def test_huge_numbers_are_outliers_or_refused_never_an_exception() -> None:
    """A 1e155 m jump used to raise OverflowError (``y ** 2``); so did predicting 1e103 s."""
    est = _converged(with_velocity=True)
    # Beyond the physical range (1e9 m, 1e5 m/s per axis): refused as unusable numbers.
    assert est.add(LeaderMeasurement(31.0, [0.0, 0.0, 1e155])) is V.NON_FINITE
    assert est.add(LeaderMeasurement(31.0, [62.0, 0.0, 0.0], [0.0, 1e155, 0.0])) is V.NON_FINITE
    assert est.add(LeaderMeasurement(31.0, [-1.7e308, 1.7e308, 0.0])) is V.NON_FINITE
    # Within it, a jump no leader makes is an outlier.
    assert est.add(LeaderMeasurement(31.0, [0.0, 0.0, 9e8])) is V.OUTLIER
    assert est.add(LeaderMeasurement(31.0, [62.0, 0.0, 0.0], [0.0, 9e4, 0.0])) is V.OUTLIER
    far = _estimate(est, 1e103)
    assert far.position_std == math.inf  # honest: nothing is known that far ahead
    assert est.add(LeaderMeasurement(31.0, [62.0, 0.0, 0.0], [2.0, 0.0, 0.0])) is V.ACCEPTED


def _converged(with_velocity: bool = False) -> LeaderEstimator:
    """A filter that has tracked a leader at 2 m/s north for 30 s (noise-free, 1 Hz)."""
    est = LeaderEstimator()
    for k in range(31):
        vel = [2.0, 0.0, 0.0] if with_velocity else None
        est.add(LeaderMeasurement(float(k), [2.0 * k, 0.0, 0.0], vel))
    return est


def test_a_500_m_jump_is_an_outlier_and_leaves_the_estimate_alone() -> None:
    est = _converged()
    before = _estimate(est, 31.0)
    assert est.add(LeaderMeasurement(31.0, [62.0, 500.0, 0.0])) is V.OUTLIER
    after = _estimate(est, 31.0)
    np.testing.assert_allclose(after.position, before.position)
    assert est.stamp == 30.0  # the outlier was not fused
    # the next genuine report is accepted and the count of consecutive outliers restarts
    assert est.add(LeaderMeasurement(31.5, [63.0, 0.0, 0.0])) is V.ACCEPTED
    _count(est, INITIALISED=1, ACCEPTED=31, OUTLIER=1)


def test_a_velocity_outlier_is_rejected() -> None:
    est = _converged(with_velocity=True)
    assert est.add(LeaderMeasurement(31.0, [62.0, 0.0, 0.0], [2.0, 40.0, 0.0])) is V.OUTLIER


def test_reset_after_max_rejections_consecutive_outliers() -> None:
    """The leader really is 500 m away: ``max_rejections`` outliers, then a restart there."""
    n = 3
    est = LeaderEstimator(EstimatorConfig(max_rejections=n))
    for k in range(10):
        est.add(_m(float(k), 2.0 * k))
    # 10 Hz, so that the restart gap (3 s) does not come first
    jumped = [LeaderMeasurement(9.1 + 0.1 * k, [18.2 + 0.2 * k, 500.0, 0.0]) for k in range(n + 2)]
    verdicts = [est.add(m) for m in jumped[: n + 1]]
    assert verdicts == [V.OUTLIER] * n + [V.RESET]
    e = _estimate(est, jumped[n].stamp)
    np.testing.assert_allclose(e.position, jumped[n].position)
    assert e.position_std == pytest.approx(CFG.position_std)  # restarted
    assert est.add(jumped[n + 1]) is V.ACCEPTED
    _count(est, INITIALISED=1, ACCEPTED=10, OUTLIER=n, RESET=1)


def test_non_consecutive_outliers_do_not_reset() -> None:
    est = LeaderEstimator(EstimatorConfig(max_rejections=2))
    est.add(_m(0.0))
    for k in range(1, 12):
        jump = k % 2 == 1
        verdict = est.add(LeaderMeasurement(0.5 * k, [0.0, 800.0 if jump else 0.0, 0.0]))
        assert verdict is (V.OUTLIER if jump else V.ACCEPTED)
    _count(est, INITIALISED=1, ACCEPTED=5, OUTLIER=6)


def test_restart_after_a_gap() -> None:
    est = LeaderEstimator(EstimatorConfig(restart_gap=3.0))
    est.add(_m(0.0, 0.0, velocity=[1.0, 0.0, 0.0]))
    est.add(_m(3.0, 3.0))  # exactly the gap: still fused
    # 3.5 s later the leader is 900 m away: not an outlier, a restart from the new report
    assert est.add(_m(6.5, 900.0)) is V.INITIALISED
    e = _estimate(est, 6.5)
    np.testing.assert_allclose(e.position, [900.0, 0.0, 0.0])
    np.testing.assert_allclose(e.velocity, 0.0)
    assert e.velocity_std == pytest.approx(CFG.initial_velocity_std)
    _count(est, INITIALISED=2, ACCEPTED=1)


def test_reset_forgets_the_leader_but_keeps_counts() -> None:
    est = LeaderEstimator()
    est.add(_m(0.0))
    est.add(_m(0.0))
    est.reset()
    assert est.predict(1.0) is None and est.stamp is None
    assert est.add(_m(0.0)) is V.INITIALISED  # not a duplicate any more
    _count(est, INITIALISED=2, DUPLICATE=1)


def test_heading_is_kept_until_a_new_one_arrives() -> None:
    est = LeaderEstimator()
    est.add(_m(0.0, heading=1.0))
    est.add(_m(1.0, 0.0))
    assert _estimate(est, 1.0).heading == 1.0
    est.add(_m(2.0, 0.0, heading=2.0))
    assert _estimate(est, 2.0).heading == 2.0


def _manoeuvre(accel: float, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Truth: 20 s north at 2 m/s, speed-up to 10 m/s, a 90° starboard turn, 20 s east.

    Both the speed-up and the turn run at |a| = ``accel``; integrated with
    1 ms steps (exact to < 1 mm for this test).
    """
    dt = 1e-3
    n = round(times[-1] / dt) + 1
    p, v = np.zeros(3), np.array([2.0, 0.0, 0.0])
    t_up = 8.0 / accel
    t_turn = 0.5 * math.pi * 10.0 / accel
    pos, vel = np.empty((n, 3)), np.empty((n, 3))
    for i in range(n):
        pos[i], vel[i] = p, v
        t = i * dt
        speed = float(np.linalg.norm(v))
        if 20.0 <= t < 20.0 + t_up:
            a = accel * v / speed
        elif 20.0 + t_up <= t < 20.0 + t_up + t_turn:
            a = accel * np.array([-v[1], v[0], 0.0]) / speed
        else:
            a = np.zeros(3)
        p, v = p + v * dt + 0.5 * a * dt * dt, v + a * dt
    idx = np.round(times / dt).astype(int)
    return pos[idx], vel[idx]


@pytest.mark.parametrize(
    ("rate", "accel", "with_velocity"),
    [
        # A ship at 2 m/s², 1 Hz GNSS; a multirotor at a_max = 5 m/s², 10 Hz.
        pytest.param(1.0, 2.0, False, id="1Hz-2mps2-position"),
        pytest.param(1.0, 2.0, True, id="1Hz-2mps2-posvel"),
        pytest.param(10.0, 5.0, False, id="10Hz-5mps2-position"),
        pytest.param(10.0, 5.0, True, id="10Hz-5mps2-posvel"),
    ],
)
def test_a_genuine_manoeuvre_is_not_rejected(
    rate: float, accel: float, with_velocity: bool
) -> None:
    """A speed-up and a turn within max_acceleration: nothing is gated out."""
    rng = np.random.default_rng(3)
    duration = 20.0 + 8.0 / accel + 0.5 * math.pi * 10.0 / accel + 20.0
    times = np.arange(0.0, duration, 1.0 / rate)
    pos, vel = _manoeuvre(accel, times)
    est = LeaderEstimator()
    for t, p, v in zip(times, pos, vel, strict=True):
        z_v = v + rng.normal(0.0, CFG.velocity_std, 3) if with_velocity else None
        est.add(LeaderMeasurement(float(t), p + rng.normal(0.0, CFG.position_std, 3), z_v))
    assert est.counts[V.OUTLIER] == 0
    assert est.counts[V.RESET] == 0
    # and it followed the manoeuvre: now ≈10 m/s east
    e = _estimate(est, float(times[-1]))
    assert np.linalg.norm(e.velocity - vel[-1]) < 1.0


def _dropout_manoeuvre(cfg: EstimatorConfig, with_velocity: bool, seed: int) -> list[V]:
    """60 s north at 3 m/s (1 Hz), then a 2 s dropout during which the leader
    turns at 5 m/s² (= max_acceleration): 10 m sideways, 10 m/s faster sideways.
    Returns the verdicts of the 10 reports after the dropout."""
    rng = np.random.default_rng(seed)
    est = LeaderEstimator(cfg)
    v0, acc, gap = np.array([3.0, 0.0, 0.0]), np.array([0.0, 5.0, 0.0]), 2.0

    def report(t: float, p: np.ndarray, v: np.ndarray) -> V:
        z_v = v + rng.normal(0.0, CFG.velocity_std, 3) if with_velocity else None
        return est.add(LeaderMeasurement(t, p + rng.normal(0.0, CFG.position_std, 3), z_v))

    for k in range(61):
        assert report(float(k), v0 * k, v0) in (V.INITIALISED, V.ACCEPTED)
    p1, v1 = v0 * (60.0 + gap) + 0.5 * acc * gap**2, v0 + acc * gap
    return [report(60.0 + gap + j, p1 + v1 * j, v1) for j in range(10)]


@pytest.mark.parametrize("with_velocity", [False, True], ids=["position-only", "posvel"])
def test_a_manoeuvre_at_max_acceleration_during_a_dropout_is_accepted(with_velocity: bool) -> None:
    """The gate's ½·a_max·τ² and a_max·τ terms let a physical manoeuvre through.

    Control: the same runs with max_acceleration = 0 lose reports (measured:
    every seed's first report for position+velocity, 4 of 20 runs for
    position-only), so the terms, not the σ-gate, are what admit it.
    """
    seeds = range(20)
    ok = [_dropout_manoeuvre(CFG, with_velocity, s) for s in seeds]
    assert all(v is V.ACCEPTED for run in ok for v in run)
    control = EstimatorConfig(max_acceleration=0.0)
    gated = [_dropout_manoeuvre(control, with_velocity, s) for s in seeds]
    if with_velocity:
        assert all(run[0] is V.OUTLIER for run in gated)
    else:
        assert any(V.OUTLIER in run for run in gated)


# -- configuration ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("process_noise", -0.1),
        ("process_noise", math.nan),
        ("position_std", 0.0),
        ("position_std", -1.0),
        ("velocity_std", 0.0),
        ("velocity_std", math.inf),
        ("initial_velocity_std", 0.0),
        ("gate_sigma", 0.0),
        ("gate_sigma", "five"),
        ("max_acceleration", -1.0),
        ("max_rejections", 0),
        ("max_rejections", 2.5),
        ("max_rejections", math.nan),
        ("restart_gap", 0.0),
        ("restart_gap", -3.0),
        ("adapt_noise", 1),
        ("noise_memory", 1.0),
        ("noise_memory", math.nan),
    ],
)
def test_config_rejects_bad_values_naming_the_field(field: str, value: object) -> None:
    with pytest.raises((ValueError, TypeError), match=rf"EstimatorConfig\.{field}\b"):
        EstimatorConfig(**{field: value})  # type: ignore[arg-type]


def test_config_accepts_edges_and_normalises_types() -> None:
    cfg = EstimatorConfig(process_noise=0, max_acceleration=0, max_rejections=2.0)  # type: ignore[arg-type]
    assert cfg.process_noise == 0.0 and isinstance(cfg.max_rejections, int)
    assert cfg.max_rejections == 2


# -- adapt_noise: the noise of reports without a σ, learnt ---------------------


def _feed(
    est: LeaderEstimator,
    rng: np.random.Generator,
    sigma_p: float,
    sigma_v: float,
    n: int = 400,
    loss: float = 0.0,
) -> tuple[float, float]:
    """A leader turning at 0.02 rad/s and 1 m/s, reported at 1 Hz (a share
    ``loss`` of the reports lost) with white noise of σ_p, σ_v but no σ;
    (RMS position error, RMS velocity error) per axis over the last half."""
    ep, ev = [], []
    w, r = 0.02, 50.0
    for k in range(n):
        if loss and rng.uniform() < loss:
            continue
        t = float(k)
        truth = np.array([r * math.sin(w * t), r * (1.0 - math.cos(w * t)), 0.0])
        v = np.array([r * w * math.cos(w * t), r * w * math.sin(w * t), 0.0])
        z = truth + rng.normal(0.0, sigma_p, 3) if sigma_p > 0 else truth
        zv = v + rng.normal(0.0, sigma_v, 3) if sigma_v > 0 else v
        est.add(LeaderMeasurement(t, z, zv))
        if k >= n // 2:
            e = _estimate(est, t)
            ep.append(e.position - truth)
            ev.append(e.velocity - v)
    return float(np.sqrt(np.mean(np.square(ep)))), float(np.sqrt(np.mean(np.square(ev))))


def _learnt(est: LeaderEstimator) -> tuple[float, float]:
    """σ_p, σ_v used for a report with a velocity and no σ, asked two ways: the
    public ``assumed_noise`` and the variances the update itself uses."""
    probe = LeaderMeasurement(0.0, np.zeros(3), np.zeros(3))
    used = (est._position_std(probe), est._velocity_std(probe))
    assert est.assumed_noise == used
    return used


@pytest.mark.parametrize(
    ("sigma_p", "sigma_v", "loss"), [(0.2, 0.05, 0.0), (4.0, 0.8, 0.0), (1.0, 0.2, 0.2)]
)
def test_adapt_noise_learns_the_noise_of_reports_without_sigma(
    sigma_p: float, sigma_v: float, loss: float
) -> None:
    """The learnt σ_p and σ_v of unreported white noise, below and above the
    defaults (1.5 m, 0.3 m/s), with and without lost reports, over a turning
    leader. Measured at writing (seed 5): within 10 % of the truth; the bound is
    25 %, the spread of a 50-report running mean."""
    est = LeaderEstimator(EstimatorConfig(adapt_noise=True, noise_memory=50.0))
    _feed(est, np.random.default_rng(5), sigma_p, sigma_v, loss=loss)
    learnt_p, learnt_v = _learnt(est)
    assert learnt_p == pytest.approx(sigma_p, rel=0.25)
    assert learnt_v == pytest.approx(sigma_v, rel=0.25)


def test_adapt_noise_on_an_exact_feed_reaches_the_floors_and_follows_it() -> None:
    """An exact feed without σ: the defaults smooth it as if it were 1.5 m /
    0.3 m/s noisy; learnt, the variances fall to the floors within 100 reports,
    and the estimate follows the turning leader several times more closely."""
    from flexfollow.estimation import MIN_LEARNT_POSITION_STD, MIN_LEARNT_VELOCITY_STD

    plain = LeaderEstimator(EstimatorConfig())
    learnt = LeaderEstimator(EstimatorConfig(adapt_noise=True))
    err_plain = _feed(plain, np.random.default_rng(2), 0.0, 0.0, n=200)
    err_learnt = _feed(learnt, np.random.default_rng(2), 0.0, 0.0, n=200)
    lp, lv = _learnt(learnt)
    assert lp < 2.0 * MIN_LEARNT_POSITION_STD and lv < 2.0 * MIN_LEARNT_VELOCITY_STD
    assert _learnt(plain) == (CFG.position_std, CFG.velocity_std)
    assert err_learnt[0] < 0.25 * err_plain[0]
    assert err_learnt[1] < 0.25 * err_plain[1]


def test_reports_with_a_sigma_or_without_velocity_are_unchanged_by_adapt_noise() -> None:
    """Reports that carry σ use it, position-only ones keep ``position_std``: the
    estimates with and without adapt_noise agree to the last bit."""
    rng = np.random.default_rng(8)
    a = LeaderEstimator(EstimatorConfig())
    b = LeaderEstimator(EstimatorConfig(adapt_noise=True))
    for k in range(200):
        t = 0.5 * k
        z = np.array([t, 0.5 * t, 0.0]) + rng.normal(0.0, 0.4, 3)
        if k < 100:
            zv = np.array([1.0, 0.5, 0.0]) + rng.normal(0.0, 0.1, 3)
            m = LeaderMeasurement(t, z, zv, position_std=0.4, velocity_std=0.1)
        else:
            m = LeaderMeasurement(t, z)
        assert a.add(m) is b.add(m)
        ea, eb = _estimate(a, t + 0.2), _estimate(b, t + 0.2)
        assert np.array_equal(ea.position, eb.position)
        assert np.array_equal(ea.velocity, eb.velocity)
        assert ea.turn_rate == eb.turn_rate
    assert _learnt(b) == (CFG.position_std, CFG.velocity_std)


def test_reset_forgets_the_learnt_noise() -> None:
    est = LeaderEstimator(EstimatorConfig(adapt_noise=True))
    _feed(est, np.random.default_rng(3), 0.0, 0.0, n=60)
    assert _learnt(est)[0] < CFG.position_std
    est.reset()
    assert _learnt(est) == (CFG.position_std, CFG.velocity_std)


def _exact_accelerating(est: LeaderEstimator, n: int, h: float = 1.0) -> None:
    """An exact feed (no σ) of a leader accelerating at 0.3 m/s² north and
    decelerating at 0.1 m/s² east, every h seconds."""
    a, v0 = np.array([0.3, -0.1, 0.0]), np.array([1.0, 4.0, 0.0])
    for k in range(n):
        t = h * k
        est.add(LeaderMeasurement(t, v0 * t + 0.5 * a * t * t, v0 + a * t))


def test_adapt_noise_does_not_read_a_constant_acceleration_as_noise() -> None:
    """The differences vanish for a constant acceleration: an exact feed of an
    accelerating leader is learnt at the floors, within 40 reports."""
    from flexfollow.estimation import MIN_LEARNT_POSITION_STD, MIN_LEARNT_VELOCITY_STD

    est = LeaderEstimator(
        EstimatorConfig(adapt_noise=True, max_acceleration=5.0, process_noise=0.5)
    )
    _exact_accelerating(est, 40)
    lp, lv = _learnt(est)
    assert lp == pytest.approx(MIN_LEARNT_POSITION_STD, rel=1e-6)
    assert lv == pytest.approx(MIN_LEARNT_VELOCITY_STD, rel=1e-6)


def test_adapt_noise_separates_the_velocity_term_of_the_position_difference() -> None:
    """At 0.5 Hz the reported velocity's noise is half of E[d_p²] (h²σ_v²/2 =
    2σ_p² for σ_p = σ_v = 0.3): leaving that term out would learn σ_p ≈ 0.42 m."""
    est = LeaderEstimator(EstimatorConfig(adapt_noise=True, noise_memory=100.0))
    rng = np.random.default_rng(12)
    for k in range(600):
        t = 2.0 * k
        truth, v = np.array([1.5 * t, 0.0, 0.0]), np.array([1.5, 0.0, 0.0])
        est.add(LeaderMeasurement(t, truth + rng.normal(0, 0.3, 3), v + rng.normal(0, 0.3, 3)))
    lp, lv = _learnt(est)
    assert lp == pytest.approx(0.3, rel=0.15)
    assert lv == pytest.approx(0.3, rel=0.15)


def test_adapt_noise_learns_only_from_three_like_reports_in_a_row() -> None:
    """Reports with a σ, or without a velocity, break the window: a feed that
    alternates them with σ-less ones is never differenced, and a restart is
    never differenced across (the leader 500 m away after a 10 s gap)."""
    est = LeaderEstimator(EstimatorConfig(adapt_noise=True))
    for k in range(60):
        t = float(k)
        p, v = np.array([2.0 * t, 0.0, 0.0]), np.array([2.0, 0.0, 0.0])
        if k % 2:
            est.add(LeaderMeasurement(t, p + 3.0 * (k % 4 - 2), v, position_std=1.0))
        else:
            est.add(LeaderMeasurement(t, p, v if k % 3 else None))
    assert _learnt(est) == (CFG.position_std, CFG.velocity_std)
    est = LeaderEstimator(EstimatorConfig(adapt_noise=True))
    _exact_accelerating(est, 30)
    before = _learnt(est)
    for k in range(3):  # restarted far away, then exact again
        t = 40.0 + k
        est.add(LeaderMeasurement(t, np.array([500.0 + 2.0 * k, 0.0, 0.0]), np.array([2.0, 0, 0])))
    assert _learnt(est) == pytest.approx(before)


def test_adapt_noise_follows_a_feed_that_turns_noisy() -> None:
    """Exact for 100 s, then 2 m / 0.2 m/s of white noise at 10 Hz: the gate
    keeps the defaults' width, so the noisy reports are fused, the learnt σ
    rises to the truth, and the filter does not lose the leader over and over."""
    est = LeaderEstimator(EstimatorConfig(adapt_noise=True))
    rng = np.random.default_rng(4)
    v = np.array([1.5, 0.5, 0.0])
    for k in range(4000):
        t = 0.1 * k
        noisy = t >= 100.0
        z = v * t + (rng.normal(0, 2.0, 3) if noisy else 0.0)
        zv = v + (rng.normal(0, 0.2, 3) if noisy else 0.0)
        est.add(LeaderMeasurement(t, z, zv))
        if k == 999:
            assert _learnt(est)[0] < 0.02
    lp, lv = _learnt(est)
    assert lp == pytest.approx(2.0, rel=0.25)
    assert lv == pytest.approx(0.2, rel=0.25)
    assert est.counts[V.RESET] == 0
    assert est.counts[V.OUTLIER] < 20


def test_adapt_noise_survives_reports_a_hair_apart() -> None:
    """Stamps 1e-160 s apart (1/h² overflows a float) are not differenced."""
    est = LeaderEstimator(EstimatorConfig(adapt_noise=True))
    for k in range(10):
        m = LeaderMeasurement(1.0 + k * 1e-160, np.array([1.0, 2.0, 0.0]), np.ones(3))
        est.add(m)
        est.add(LeaderMeasurement(2.0 + k, np.array([1.0 + k, 2.0, 0.0]), np.ones(3)))
    e = _estimate(est, 20.0)
    assert np.all(np.isfinite(e.position)) and all(map(math.isfinite, _learnt(est)))


@pytest.mark.parametrize(
    "report",
    [
        LeaderMeasurement(0.0, [10.0, 0.0, 0.0], [0.5, 0.0, 0.0], velocity_std=1e154),
        LeaderMeasurement(0.0, [10.0, 0.0, 0.0], [0.5, 0.0, 0.0], position_std=1e10),
    ],
)
def test_a_sigma_wider_than_the_physical_range_is_refused(report: LeaderMeasurement) -> None:
    """Regression (fuzzing): σ_v = 1e154 passed the σ² check and overflowed the
    course filter's (σ_v / v)² (OverflowError), leaving a half-started estimate."""
    est = LeaderEstimator()
    assert est.add(report) is MeasurementVerdict.NON_FINITE
    assert est.predict(0.0) is None
    # the widest σ that is accepted still gives a finite estimate
    ok = LeaderMeasurement(0.0, [10.0, 0.0, 0.0], [0.05, 0.0, 0.0], velocity_std=1e5)
    assert est.add(ok) is MeasurementVerdict.INITIALISED
    e = est.predict(1.0)
    assert e is not None and np.all(np.isfinite(e.position)) and np.all(np.isfinite(e.velocity))
