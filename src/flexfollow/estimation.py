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

Turn rate (docs/guidance-law.md §8.1, G21; beyond the paper). A
second, decoupled filter tracks the leader's course χ and turn rate ω = χ̇
(positive to starboard) with a constant-turn-rate model,

    [χ, ω](t+τ) = [[1, τ], [0, 1]] [χ, ω](t),  Q = q_ω [[τ³/3, τ²/2], [τ²/2, τ]],

measured by the course of each report's velocity (or of the fused velocity
for position-only reports), σ_χ = σ_v / |v_xy|, innovation wrapped to
(−π, π]. On a straight leg the course is constant and ω stays at zero; at
the default q_ω it follows the onset of a turn within a few seconds. It is
the coordinated-turn model's turn rate, run as its own 2-state filter so
the position filter keeps its closed form. With ``turn_model`` the mean is
also propagated along the arc (velocity rotated by ω τ), which removes the
constant-velocity model's lag in turns; without it the position filter is
exactly the constant-velocity filter above.

Reports without a σ (``adapt_noise``, off by default). A feed that carries no
accuracy gets the defaults σ_p = 1.5 m, σ_v = 0.3 m/s, and an exact or RTK-grade
track is then smoothed as if it were that noisy. With ``adapt_noise`` the
filter learns σ_v and σ_p of reports that carry a velocity and neither σ from
differences of the reports themselves, which vanish for a leader at constant
acceleration (difference-based variance estimation: Gasser, Sroka &
Jennen-Steinmetz 1986, *Biometrika* 73(3), estimate a regression's noise from
three neighbouring points; d_p below is the same idea with the reported
velocity). For three consecutive fused reports at spacings h₀, h₁, per
horizontal axis (a surface leader's exact z would bias a 3-D mean):

    d_v = (v₂ − v₁)/h₁ − (v₁ − v₀)/h₀,         E[d_v²] = σ_v² (1/h₀² + (1/h₀ + 1/h₁)² + 1/h₁²),
    d_p = p₂ − p₁ − h₁ (v₂ + v₁)/2,            E[d_p²] = 2 σ_p² + h₁² σ_v²/2.

Running means of these, solved for σ² (equal weights over the first
``noise_memory`` differences, then the last ``noise_memory``), replace the
defaults for such reports, at least :data:`MIN_LEARNT_POSITION_STD` and
:data:`MIN_LEARNT_VELOCITY_STD`; a σ a report lacks is the learnt one. The gate
keeps the defaults' width, so that a feed that turns noisier is still fused,
and learnt from. It assumes white errors. Errors correlated over seconds (an
EKF's output, raw GNSS) are seen only in their fast part and learnt too small
(1.5 m of 20 s-correlated error as about 0.35 m at 1 Hz), and the filter then
trusts such a feed too much. The leader's own manoeuvres beyond a constant
acceleration add to the learnt σ_v: a steady turn about ω⁴ u² h⁴/18, the
corner of a piecewise-linear track a spike.

Recorded tracks (``track_jumps``): a report whose position agrees with the
prediction but whose velocity jumps (the corner of a piecewise-linear replay)
is fused, its velocity trusted, rather than counted as an outlier; a
position-only report after a gap longer than ``restart_gap`` restarts with
the velocity of the chord from the last fix instead of zero.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from flexfollow import _checks, defaults
from flexfollow.angles import wrap_pi
from flexfollow.geometry import MAX_COORDINATE, MAX_VELOCITY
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
        turn_rate_noise: q_ω [rad²/s³], white turn-acceleration density of
            the turn-rate filter.
        speed_rate_noise: q_s [m²/s⁵], white jerk density of the filter on
            the horizontal speed and its rate (the along-track acceleration).
        min_turn_speed: [m/s] below which the course is meaningless and the
            turn-rate filter restarts at ω = 0.
        max_turn_rate: |ω| limit [rad/s] (also limited to a_max / |v|).
        turn_model: propagate the mean along the estimated arc; None = the
            caller decides (a standalone estimator: False; a
            :class:`~flexfollow.Follower`: its profile).
        track_jumps: fuse velocity jumps whose position agrees and restart a
            position-only track after a gap with the chord velocity; None as
            for ``turn_model``.
        adapt_noise: learn σ_p and σ_v of reports that carry a velocity but no
            σ from the reports (module docs), instead of using ``position_std``
            and ``velocity_std`` for them throughout. For white errors only:
            errors correlated over seconds (an EKF's output) are learnt too small.
        noise_memory: [reports] ≥ 2, how many reports the learnt variances
            average over (α = 1/noise_memory).
    """

    process_noise: float = 0.5
    position_std: float = 1.5
    velocity_std: float = 0.3
    initial_velocity_std: float = 10.0
    gate_sigma: float = 5.0
    max_acceleration: float = 5.0
    max_rejections: int = 5
    restart_gap: float = defaults.TIMEOUT
    turn_rate_noise: float = 2e-4
    speed_rate_noise: float = 0.05
    min_turn_speed: float = 0.5
    max_turn_rate: float = 0.5
    turn_model: bool | None = None
    track_jumps: bool | None = None
    adapt_noise: bool = False
    noise_memory: float = 20.0

    def __post_init__(self) -> None:
        c = _checks
        for name in ("turn_rate_noise", "speed_rate_noise", "min_turn_speed"):
            value = c.at_least(f"EstimatorConfig.{name}", getattr(self, name), 0.0)
            object.__setattr__(self, name, value)
        object.__setattr__(
            self,
            "max_turn_rate",
            c.between("EstimatorConfig.max_turn_rate", self.max_turn_rate, 0.0, 10.0),
        )
        for name in ("turn_model", "track_jumps"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, bool):
                raise TypeError(f"EstimatorConfig.{name} must be a bool or None, got {value!r}")
        if not isinstance(self.adapt_noise, bool):
            raise TypeError(f"EstimatorConfig.adapt_noise must be a bool, got {self.adapt_noise!r}")
        object.__setattr__(
            self,
            "noise_memory",
            c.between("EstimatorConfig.noise_memory", self.noise_memory, 2.0, 1.0e6),
        )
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
        turn_rate: ω [rad/s], the leader's estimated turn rate about NED down
            (positive to starboard); 0 when unknown.
        turn_rate_std: 1-σ of ω [rad/s] (inf when unknown).
        speed_rate: ṡ [m/s²], the rate of the leader's horizontal speed (its
            along-track acceleration); 0 when unknown.
    """

    t: float
    stamp: float
    age: float
    position: FloatArray
    velocity: FloatArray
    position_std: float
    velocity_std: float
    heading: float | None
    turn_rate: float = 0.0
    turn_rate_std: float = math.inf
    speed_rate: float = 0.0


class LeaderEstimator:
    """Constant-velocity Kalman filter over timestamped leader reports,
    with a turn-rate filter on the course (module docs)."""

    def __init__(self, config: EstimatorConfig | None = None) -> None:
        self.config = config if config is not None else EstimatorConfig()
        self._turn_model = bool(self.config.turn_model)
        self._track_jumps = bool(self.config.track_jumps)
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
        self._reset_turn()
        self._noise = _NoiseLearner(self.config) if self.config.adapt_noise else None

    def _reset_turn(self) -> None:
        self._chi: float | None = None  # course [rad]; None: the turn filter is not running
        self._omega = 0.0
        self._C = (0.0, 0.0, 0.0)  # (P_χχ, P_χω, P_ωω)
        self._s: float | None = None  # horizontal speed [m/s]; None: not running
        self._sdot = 0.0
        self._Cs = (0.0, 0.0, 0.0)  # (P_ss, P_sṡ, P_ṡṡ)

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

    @property
    def assumed_noise(self) -> tuple[float, float]:
        """(σ_p [m], σ_v [m/s]) the filter uses for a report with a velocity but
        no σ: learnt from such reports with ``adapt_noise``, else the config's
        ``position_std`` and ``velocity_std``."""
        probe = _NO_SIGMA
        return self._position_std(probe), self._velocity_std(probe)

    @property
    def turn_rate(self) -> float:
        """ω [rad/s] at the newest stamp (0 when unknown)."""
        return self._omega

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
        sp = self._position_std(m)
        rp = sp * sp
        mp = m.position.tolist()
        yp = [mp[0] - p[0], mp[1] - p[1], mp[2] - p[2]]
        s_pp = ppp + rp
        # a learnt σ (adapt_noise) never narrows the gate below the default's: a
        # feed that gets noisier must still reach the learner
        g_pp = s_pp if self._noise is None else ppp + max(rp, cfg.position_std**2)
        bound = cfg.gate_sigma * math.sqrt(g_pp) + 0.5 * cfg.max_acceleration * tau * tau
        outlier = math.hypot(*yp) > bound  # hypot: no OverflowError for huge jumps
        yv: list[float] | None = None
        rv = 0.0
        if m.velocity is not None:
            sv = self._velocity_std(m)
            rv = sv * sv
            mv = m.velocity.tolist()
            yv = [mv[0] - v[0], mv[1] - v[1], mv[2] - v[2]]
            jump = math.hypot(*yv)
            g_vv = rv if self._noise is None else max(rv, cfg.velocity_std**2)
            bound_v = cfg.gate_sigma * math.sqrt(pvv + g_vv) + cfg.max_acceleration * tau
            if jump > bound_v and not outlier and self._track_jumps:
                # The position agrees: a corner of the track, not a corrupt report.
                # Widen the velocity prior so the reported velocity is believed.
                pvv = max(pvv, jump * jump)
            else:
                outlier = outlier or jump > bound_v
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
            new_p = [
                p[0] + k11 * yp[0] + k12 * yv[0],
                p[1] + k11 * yp[1] + k12 * yv[1],
                p[2] + k11 * yp[2] + k12 * yv[2],
            ]
            new_v = [
                v[0] + k21 * yp[0] + k22 * yv[0],
                v[1] + k21 * yp[1] + k22 * yv[1],
                v[2] + k21 * yp[2] + k22 * yv[2],
            ]
            n_pp = ppp - (k11 * ppp + k12 * ppv)
            n_pv = ppv - (k11 * ppv + k12 * pvv)
            n_vv = pvv - (k21 * ppv + k22 * pvv)
            new_P = _psd((n_pp, n_pv, n_vv))
        if not all(map(math.isfinite, (*new_p, *new_v, *new_P))):
            return MeasurementVerdict.NON_FINITE  # overflow: keep the last good state
        if self._noise is not None:
            self._noise.add(m)
        self._rejections = 0
        self._p, self._v, self._P = new_p, new_v, new_P
        self._update_turn(m, tau)
        self._stamp = m.stamp
        if m.heading is not None:
            self._heading = m.heading
        return MeasurementVerdict.ACCEPTED

    def _start(self, m: LeaderMeasurement) -> None:
        cfg = self.config
        sp = self._position_std(m)
        prev_p, prev_stamp = self._p, self._stamp
        self._p = m.position.tolist()
        if m.velocity is not None:
            sv = self._velocity_std(m)
            self._v = m.velocity.tolist()
        elif self._track_jumps and prev_stamp is not None and m.stamp > prev_stamp:
            # A sparse track: the chord from the last fix is the best velocity we have.
            gap = m.stamp - prev_stamp
            self._v = [(self._p[i] - prev_p[i]) / gap for i in range(3)]
            sv = math.sqrt(2.0) * sp / gap + 0.5 * cfg.max_acceleration * gap
            sv = min(sv, cfg.initial_velocity_std)
        else:
            sv = cfg.initial_velocity_std
            self._v = [0.0, 0.0, 0.0]
        self._P = (sp * sp, 0.0, sv * sv)
        self._stamp = m.stamp
        if m.heading is not None:  # a report without heading keeps the known one
            self._heading = m.heading
        self._rejections = 0
        self._reset_turn()
        if self._noise is not None:
            self._noise.restart(m)
        self._update_turn(m, 0.0)

    def _update_turn(self, m: LeaderMeasurement, tau: float) -> None:
        """One step of the course / turn-rate filter (module docs)."""
        cfg = self.config
        if m.velocity is not None:
            vn, ve, _ = m.velocity.tolist()
            sv = self._velocity_std(m)
        else:
            vn, ve = self._v[0], self._v[1]
            sv = math.sqrt(self._P[2])
        speed = math.hypot(vn, ve)
        self._update_speed(speed, sv * sv, tau)
        if not speed >= max(cfg.min_turn_speed, 1e-6):
            self._chi, self._omega, self._C = None, 0.0, (0.0, 0.0, 0.0)
            return
        chi_m = math.atan2(ve, vn)
        r = (sv / speed) ** 2
        if self._chi is None or not r < 1.0:  # (re)start; σ_χ ≥ 1 rad says nothing
            if r < 1.0:
                self._chi, self._omega = chi_m, 0.0
                w0 = min(cfg.max_turn_rate, 0.1)
                self._C = (r, 0.0, w0 * w0)
            return
        q = cfg.turn_rate_noise
        cc, cw, ww = self._C
        chi = self._chi + tau * self._omega
        cc = cc + 2.0 * tau * cw + tau * tau * ww + q * tau * tau * tau / 3.0
        cw = cw + tau * ww + q * tau * tau / 2.0
        ww = ww + q * tau
        y = wrap_pi(chi_m - chi)
        s = cc + r
        k1, k2 = cc / s, cw / s
        chi += k1 * y
        omega = self._omega + k2 * y
        c_new = _psd(((1.0 - k1) * cc, (1.0 - k1) * cw, ww - k2 * cw))
        w_max = min(cfg.max_turn_rate, cfg.max_acceleration / speed)
        omega = min(max(omega, -w_max), w_max)
        if not (math.isfinite(chi) and math.isfinite(omega)):
            self._chi, self._omega, self._C = None, 0.0, (0.0, 0.0, 0.0)
            return
        self._chi, self._omega, self._C = wrap_pi(chi), omega, c_new

    def _position_std(self, m: LeaderMeasurement) -> float:
        """σ_p of a report [m]: its own, else the learnt one (``adapt_noise``, a
        report with a velocity), else ``position_std``."""
        if m.position_std is not None:
            return m.position_std
        if self._noise is not None and m.velocity is not None:
            return math.sqrt(self._noise.position_variance)
        return self.config.position_std

    def _velocity_std(self, m: LeaderMeasurement) -> float:
        """σ_v of a report with a velocity [m/s] (as :meth:`_position_std`)."""
        if m.velocity_std is not None:
            return m.velocity_std
        if self._noise is not None:
            return math.sqrt(self._noise.velocity_variance)
        return self.config.velocity_std

    def _update_speed(self, speed: float, r: float, tau: float) -> None:
        """One step of the filter on [s, ṡ] (the same model as the course filter)."""
        cfg = self.config
        if self._s is None or tau <= 0.0:
            self._s, self._sdot = speed, 0.0
            self._Cs = (r, 0.0, cfg.max_acceleration * cfg.max_acceleration)
            return
        q = cfg.speed_rate_noise
        cc, cw, ww = self._Cs
        s = self._s + tau * self._sdot
        cc = cc + 2.0 * tau * cw + tau * tau * ww + q * tau * tau * tau / 3.0
        cw = cw + tau * ww + q * tau * tau / 2.0
        ww = ww + q * tau
        y = speed - s
        k1, k2 = cc / (cc + r), cw / (cc + r)
        s, sdot = s + k1 * y, self._sdot + k2 * y
        sdot = min(max(sdot, -cfg.max_acceleration), cfg.max_acceleration)
        if math.isfinite(s) and math.isfinite(sdot):
            self._s, self._sdot = s, sdot
            self._Cs = _psd(((1.0 - k1) * cc, (1.0 - k1) * cw, ww - k2 * cw))

    def _predicted(self, tau: float) -> tuple[list[float], list[float], tuple[float, float, float]]:
        """Mean and covariance propagated by τ ≥ 0 (F P Fᵀ + Q); along the arc
        of the estimated turn with ``turn_model``."""
        q = self.config.process_noise
        ppp, ppv, pvv = self._P
        v0 = self._v
        w = self._omega
        if self._turn_model and w != 0.0 and tau > 0.0:
            th = w * tau
            c, s = math.cos(th), math.sin(th)
            si, ci = s / w, (1.0 - c) / w  # ∫₀^τ cos(ωt) dt, ∫₀^τ sin(ωt) dt
            p = [
                self._p[0] + si * v0[0] - ci * v0[1],
                self._p[1] + ci * v0[0] + si * v0[1],
                self._p[2] + tau * v0[2],
            ]
            v = [c * v0[0] - s * v0[1], s * v0[0] + c * v0[1], v0[2]]
        else:
            p0 = self._p
            p = [p0[0] + tau * v0[0], p0[1] + tau * v0[1], p0[2] + tau * v0[2]]
            v = list(v0)
        # τ·τ·τ, not τ**3: a huge τ overflows to inf instead of raising OverflowError.
        n_pp = ppp + 2.0 * tau * ppv + tau * tau * pvv + q * tau * tau * tau / 3.0
        n_pv = ppv + tau * pvv + q * tau * tau / 2.0
        n_vv = pvv + q * tau
        return p, v, _psd((n_pp, n_pv, n_vv))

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
        w_std = math.inf
        if self._chi is not None:
            w_std = math.sqrt(self._C[2] + self.config.turn_rate_noise * max(tau, 0.0))
        return _checks.unchecked(  # every field: LeaderEstimate(...) without its __init__
            LeaderEstimate,
            t=t,
            stamp=self._stamp,
            age=tau,
            position=np.array(p),
            velocity=np.array(v),
            position_std=math.sqrt(ppp),
            velocity_std=math.sqrt(pvv),
            heading=self._heading,
            turn_rate=self._omega,
            turn_rate_std=w_std,
            speed_rate=self._sdot,
        )


_NO_SIGMA = LeaderMeasurement.unchecked(0.0, np.zeros(3), np.zeros(3), None, None, None)
"""A report with a velocity and neither σ, for :attr:`LeaderEstimator.assumed_noise`."""

MIN_LEARNT_POSITION_STD = 0.01
"""[m] the smallest σ_p ``adapt_noise`` learns (an exact feed: MAVLink's 1e-7°
of latitude is 0.011 m)."""
MIN_LEARNT_VELOCITY_STD = 0.005
"""[m/s] the smallest σ_v ``adapt_noise`` learns (MAVLink sends velocities in cm/s)."""


MIN_NOISE_SPACING = 1.0e-3
"""[s] reports closer together than this are not differenced (``adapt_noise``):
their differences say nothing a longer spacing does not, and 1/h² overflows."""


class _NoiseLearner:
    """σ_p², σ_v² of reports with a velocity and no σ, from the reports'
    differences (``adapt_noise``, module docs)."""

    def __init__(self, config: EstimatorConfig) -> None:
        self.memory = config.noise_memory
        self.velocity_variance = config.velocity_std * config.velocity_std
        self.position_variance = config.position_std * config.position_std
        self._n = 0  # differences learnt from
        self._last: list[tuple[float, list[float], list[float]]] = []

    def restart(self, m: LeaderMeasurement) -> None:
        """A (re)started track: differences never span the restart."""
        self._last = []
        self.add(m)

    def add(self, m: LeaderMeasurement) -> None:
        if m.velocity is None or m.velocity_std is not None or m.position_std is not None:
            self._last = []  # the differences need three like reports in a row
            return
        self._last = [*self._last[-2:], (m.stamp, m.position.tolist(), m.velocity.tolist())]
        if len(self._last) < 3:
            return
        (t0, _, v0), (t1, p1, v1), (t2, p2, v2) = self._last
        h0, h1 = t1 - t0, t2 - t1
        if not (h0 >= MIN_NOISE_SPACING and h1 >= MIN_NOISE_SPACING):
            return
        # the first differences average equally, then over the last noise_memory
        a = max(1.0 / (self._n + 1), 1.0 / self.memory)
        i0, i1 = 1.0 / h0, 1.0 / h1
        w = i0 * i0 + (i0 + i1) * (i0 + i1) + i1 * i1
        dv = dp = 0.0
        for i in range(2):  # the horizontal axes: a surface leader's z is exact
            e = (v2[i] - v1[i]) * i1 - (v1[i] - v0[i]) * i0
            dv += 0.5 * e * e
            e = p2[i] - p1[i] - 0.5 * h1 * (v2[i] + v1[i])
            dp += 0.5 * e * e
        vv = (1.0 - a) * self.velocity_variance + a * dv / w
        pp = (1.0 - a) * self.position_variance + a * 0.5 * (dp - 0.5 * h1 * h1 * vv)
        if math.isfinite(vv) and math.isfinite(pp):
            self._n += 1
            self.velocity_variance = max(vv, MIN_LEARNT_VELOCITY_STD * MIN_LEARNT_VELOCITY_STD)
            self.position_variance = max(pp, MIN_LEARNT_POSITION_STD * MIN_LEARNT_POSITION_STD)


def _variances_usable(m: LeaderMeasurement) -> bool:
    """The report's σ² are normal numbers (a σ of 1e-200 or 1e200 would break the
    filter), its σ no wider than the range itself (σ_p ≤ geometry.MAX_COORDINATE,
    σ_v ≤ MAX_VELOCITY: a σ_v of 1e154 overflowed the course filter's (σ_v / v)²)
    and its numbers lie in the physical range: a report at 1e308 m would
    overflow the law downstream."""
    x, y, z = m.position.tolist()
    if not (abs(x) <= MAX_COORDINATE and abs(y) <= MAX_COORDINATE and abs(z) <= MAX_COORDINATE):
        return False
    if m.velocity is not None:
        x, y, z = m.velocity.tolist()
        if not (abs(x) <= MAX_VELOCITY and abs(y) <= MAX_VELOCITY and abs(z) <= MAX_VELOCITY):
            return False
    for std, limit in ((m.position_std, MAX_COORDINATE), (m.velocity_std, MAX_VELOCITY)):
        if std is not None and not (0.0 < std * std < math.inf and std <= limit):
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
