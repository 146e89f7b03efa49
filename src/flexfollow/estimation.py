"""Leader-state estimation: a constant-velocity Kalman filter with gating.

The paper needs the leader's position *and velocity* and allows "the
respective velocities ... from positions" (Sec. II). Real feeds are
noisy, late, out of order, duplicated or missing; this module turns them
into an estimate predicted to the follower's control time.

Model (per NED axis, the three axes independent; Bar-Shalom, Li &
Kirubarajan 2001, *Estimation with Applications to Tracking and
Navigation*, Sec. 6.2.2, continuous white-noise acceleration):

    x = [p, v],  x(t+τ) = F x(t),  F = [[1, τ], [0, 1]],
    Q(τ) = q [[τ³/3, τ²/2], [τ²/2, τ]]      (q [m²/s³], ``process_noise``).

Position reports update with H = [1, 0]; position+velocity reports with
H = I. Noise is isotropic, so the 2×2 covariance is shared by the three
axes and the filter runs on Python floats (a few µs per measurement).

Gating: a report is an outlier when its position innovation y (a 3-vector)
exceeds what noise and any physical manoeuvre could explain,

    |y| > g·√S + ½ a_max τ²,

with S the innovation variance per axis, g = ``gate_sigma`` and a_max =
``max_acceleration`` (likewise for velocity: |y_v| > g·√S_v + a_max τ).
After ``max_rejections`` consecutive outliers the filter trusts the data
and restarts from the newest report (a leader that was really elsewhere).
A report older than the newest accepted one is ignored (out of order), one
with the same stamp is a duplicate, one with a non-finite number is
refused; each outcome is counted. After a gap longer than ``restart_gap``
the filter restarts from the new report.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from flexfollow import _checks
from flexfollow.state import LeaderMeasurement

FloatArray = _checks.FloatArray


class MeasurementVerdict(StrEnum):
    """What the estimator did with one leader report."""

    INITIALISED = "initialised"
    """Started (or restarted after a gap) the filter from this report."""
    ACCEPTED = "accepted"
    """Fused into the estimate."""
    RESET = "reset"
    """Restarted from this report after ``max_rejections`` consecutive outliers."""
    OUTLIER = "outlier"
    """Rejected: a jump no physical leader makes (see the module docs)."""
    OUT_OF_ORDER = "out_of_order"
    """Ignored: older than the newest accepted report."""
    DUPLICATE = "duplicate"
    """Ignored: same stamp as the newest accepted report."""
    NON_FINITE = "non_finite"
    """Refused: NaN or infinite number, a non-positive standard deviation, or
    numbers so large that the filter's arithmetic would overflow."""


@dataclass(frozen=True)
class EstimatorConfig:
    """Tuning of :class:`LeaderEstimator`.

    Attributes:
        process_noise: q [m²/s³], white-acceleration spectral density. 0.5
            suits ships and AUVs (manoeuvres of ~0.5 m/s² over tens of
            seconds); raise it for multirotors.
        position_std: σ_p [m] used when a report carries none (GNSS: ~1.5).
        velocity_std: σ_v [m/s] used when a report carries none.
        initial_velocity_std: σ_v [m/s] at start from a position-only report.
        gate_sigma: g [-], innovation gate in standard deviations.
        max_acceleration: a_max [m/s²] the leader can physically reach.
        max_rejections: consecutive outliers before restarting from the data.
        restart_gap: τ [s] without data after which the next report restarts
            the filter (ArduPilot and PX4 call the leader lost after 3 s).
    """

    process_noise: float = 0.5
    position_std: float = 1.5
    velocity_std: float = 0.3
    initial_velocity_std: float = 10.0
    gate_sigma: float = 5.0
    max_acceleration: float = 5.0
    max_rejections: int = 5
    restart_gap: float = 3.0

    def __post_init__(self) -> None:
        c = _checks
        object.__setattr__(
            self,
            "process_noise",
            c.at_least("EstimatorConfig.process_noise", self.process_noise, 0),
        )
        for name in ("position_std", "velocity_std", "initial_velocity_std", "gate_sigma"):
            value = c.at_least(f"EstimatorConfig.{name}", getattr(self, name), 0.0, strict=True)
            object.__setattr__(self, name, value)
        object.__setattr__(
            self,
            "max_acceleration",
            c.at_least("EstimatorConfig.max_acceleration", self.max_acceleration, 0.0),
        )
        rej = c.at_least("EstimatorConfig.max_rejections", self.max_rejections, 1.0)
        if rej != int(rej):
            raise ValueError(
                "EstimatorConfig.max_rejections must be a whole number, "
                f"got {self.max_rejections!r}"
            )
        object.__setattr__(self, "max_rejections", int(rej))
        object.__setattr__(
            self,
            "restart_gap",
            c.at_least("EstimatorConfig.restart_gap", self.restart_gap, 0.0, strict=True),
        )


@dataclass(frozen=True)
class LeaderEstimate:
    """The leader's state predicted to a control time.

    Attributes:
        t: the time the estimate is predicted to [s].
        stamp: stamp of the newest report fused [s].
        age: t − stamp [s] (how far the estimate is extrapolated).
        position: (3,) NED [m]; velocity: (3,) NED [m/s].
        position_std, velocity_std: 1-σ per axis [m], [m/s].
        heading: the newest reported heading [rad], or None.
    """

    t: float
    stamp: float
    age: float
    position: FloatArray
    velocity: FloatArray
    position_std: float
    velocity_std: float
    heading: float | None


class LeaderEstimator:
    """Constant-velocity Kalman filter over timestamped leader reports."""

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = config if config is not None else EstimatorConfig()
        self._counts: Counter[MeasurementVerdict] = Counter()
        self.reset()

    def reset(self) -> None:
        """Forget the leader (counters are kept)."""
        self._stamp: float | None = None
        self._p = [0.0, 0.0, 0.0]
        self._v = [0.0, 0.0, 0.0]
        self._P = (0.0, 0.0, 0.0)  # (P_pp, P_pv, P_vv), shared by the axes
        self._heading: float | None = None
        self._rejections = 0

    @property
    def counts(self) -> Mapping[MeasurementVerdict, int]:
        """How many reports got each verdict since construction."""
        return {v: self._counts.get(v, 0) for v in MeasurementVerdict}

    @property
    def initialised(self) -> bool:
        return self._stamp is not None

    @property
    def stamp(self) -> float | None:
        """Stamp of the newest fused report, or None before the first."""
        return self._stamp

    def add(self, m: LeaderMeasurement) -> MeasurementVerdict:
        """Fuse one report; returns (and counts) what was done with it."""
        verdict = self._add(m)
        self._counts[verdict] += 1
        return verdict

    def _add(self, m: LeaderMeasurement) -> MeasurementVerdict:
        if not m.is_finite() or not _variances_usable(m):
            return MeasurementVerdict.NON_FINITE
        cfg = self.config
        if self._stamp is None or m.stamp - self._stamp > cfg.restart_gap:
            self._start(m)
            return MeasurementVerdict.INITIALISED
        if m.stamp < self._stamp:
            return MeasurementVerdict.OUT_OF_ORDER
        if m.stamp == self._stamp:
            return MeasurementVerdict.DUPLICATE
        tau = m.stamp - self._stamp
        p, v, (ppp, ppv, pvv) = self._predicted(tau)
        sp = m.position_std if m.position_std is not None else cfg.position_std
        rp = sp * sp
        mp = m.position.tolist()
        yp = [mp[i] - p[i] for i in range(3)]
        s_pp = ppp + rp
        bound = cfg.gate_sigma * math.sqrt(s_pp) + 0.5 * cfg.max_acceleration * tau * tau
        outlier = math.hypot(*yp) > bound  # hypot: no OverflowError for huge jumps
        yv: list[float] | None = None
        rv = 0.0
        if m.velocity is not None:
            sv = m.velocity_std if m.velocity_std is not None else cfg.velocity_std
            rv = sv * sv
            mv = m.velocity.tolist()
            yv = [mv[i] - v[i] for i in range(3)]
            bound_v = cfg.gate_sigma * math.sqrt(pvv + rv) + cfg.max_acceleration * tau
            outlier = outlier or math.hypot(*yv) > bound_v
        if outlier:
            self._rejections += 1
            if self._rejections > cfg.max_rejections:  # max_rejections rejected, then restart
                self._start(m)
                return MeasurementVerdict.RESET
            return MeasurementVerdict.OUTLIER
        if yv is None:
            # H = [1, 0]: K = [P_pp, P_pv] / S.
            kp, kv = ppp / s_pp, ppv / s_pp
            new_p = [p[i] + kp * yp[i] for i in range(3)]
            new_v = [v[i] + kv * yp[i] for i in range(3)]
            new_P = _psd(((1.0 - kp) * ppp, (1.0 - kp) * ppv, pvv - kv * ppv))
        else:
            # H = I: K = P S⁻¹ with S = P + diag(r_p, r_v); P⁺ = P − K P.
            a, b, d = ppp + rp, ppv, pvv + rv
            det = a * d - b * b
            if not det > 0.0:  # S numerically singular: σ far below the filter's own spread
                return MeasurementVerdict.NON_FINITE
            ia, ib, id_ = d / det, -b / det, a / det
            k11, k12 = ppp * ia + ppv * ib, ppp * ib + ppv * id_
            k21, k22 = ppv * ia + pvv * ib, ppv * ib + pvv * id_
            new_p = [p[i] + k11 * yp[i] + k12 * yv[i] for i in range(3)]
            new_v = [v[i] + k21 * yp[i] + k22 * yv[i] for i in range(3)]
            n_pp = ppp - (k11 * ppp + k12 * ppv)
            n_pv = ppv - (k11 * ppv + k12 * pvv)
            n_vv = pvv - (k21 * ppv + k22 * pvv)
            new_P = _psd((n_pp, n_pv, n_vv))
        if not all(math.isfinite(x) for x in (*new_p, *new_v, *new_P)):
            return MeasurementVerdict.NON_FINITE  # overflow: keep the last good state
        self._rejections = 0
        self._p, self._v, self._P = new_p, new_v, new_P
        self._stamp = m.stamp
        if m.heading is not None:
            self._heading = m.heading
        return MeasurementVerdict.ACCEPTED

    def _start(self, m: LeaderMeasurement) -> None:
        cfg = self.config
        sp = m.position_std if m.position_std is not None else cfg.position_std
        self._p = m.position.tolist()
        if m.velocity is not None:
            sv = m.velocity_std if m.velocity_std is not None else cfg.velocity_std
            self._v = m.velocity.tolist()
        else:
            sv = cfg.initial_velocity_std
            self._v = [0.0, 0.0, 0.0]
        self._P = (sp * sp, 0.0, sv * sv)
        self._stamp = m.stamp
        if m.heading is not None:  # a report without heading keeps the known one
            self._heading = m.heading
        self._rejections = 0

    def _predicted(self, tau: float) -> tuple[list[float], list[float], tuple[float, float, float]]:
        """Mean and covariance propagated by τ ≥ 0 (F P Fᵀ + Q)."""
        q = self.config.process_noise
        ppp, ppv, pvv = self._P
        p = [self._p[i] + tau * self._v[i] for i in range(3)]
        # τ·τ·τ, not τ**3: a huge τ overflows to inf instead of raising OverflowError.
        n_pp = ppp + 2.0 * tau * ppv + tau * tau * pvv + q * tau * tau * tau / 3.0
        n_pv = ppv + tau * pvv + q * tau * tau / 2.0
        n_vv = pvv + q * tau
        return p, list(self._v), _psd((n_pp, n_pv, n_vv))

    def predict(self, t: float) -> LeaderEstimate | None:
        """The estimate extrapolated to time ``t`` (latency compensation).

        Returns None before the first report. The filter itself is not
        changed. A ``t`` earlier than the newest stamp interpolates the mean
        backwards and keeps the covariance at the stamp.
        """
        if self._stamp is None:
            return None
        t = _checks.finite("LeaderEstimator.predict: t", t)
        tau = t - self._stamp
        p, v, (ppp, _, pvv) = self._predicted(max(tau, 0.0))
        if tau < 0.0:
            p = [self._p[i] + tau * self._v[i] for i in range(3)]
        return LeaderEstimate(
            t=t,
            stamp=self._stamp,
            age=tau,
            position=np.array(p),
            velocity=np.array(v),
            position_std=math.sqrt(ppp),
            velocity_std=math.sqrt(pvv),
            heading=self._heading,
        )


def _variances_usable(m: LeaderMeasurement) -> bool:
    """The report's σ² are normal numbers (a σ of 1e-200 or 1e200 would break the filter)."""
    for std in (m.position_std, m.velocity_std):
        if std is not None and not 0.0 < std * std < math.inf:
            return False
    return True


def _psd(cov: tuple[float, float, float]) -> tuple[float, float, float]:
    """(P_pp, P_pv, P_vv) made positive semi-definite again.

    ``P − K P`` loses PSD to rounding when a report is far more accurate than
    the estimate (σ_v = 1e-8 gave P_vv = −1e-16 and a math domain error in
    :meth:`LeaderEstimator.predict`).
    """
    pp, pv, vv = max(cov[0], 0.0), cov[1], max(cov[2], 0.0)
    lim = math.sqrt(pp * vv)
    return pp, min(max(pv, -lim), lim), vv
