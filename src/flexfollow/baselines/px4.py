"""Baseline 4: PX4 Follow-Target, re-implemented behind flexfollow's controller interface.

Describes PX4's follow-target flight task as of **PX4 v1.14**
(``flight_mode_manager/tasks/AutoFollowTarget`` and its target estimator),
re-implemented from the description in docs/baselines.md (no upstream
code). One :meth:`PX4FollowTarget.update` call

1. takes the reports that arrived (:class:`~flexfollow.baselines.common.LeaderTrack`
   rules: NaN, out-of-order, duplicate and far-future reports are ignored and
   counted) and fuses every accepted one into an **α-β-γ target estimator**
   (:class:`AlphaBetaGammaEstimator`): β = RS^(1/3), G_p = 1 − β³,
   H_p = 1.5(1 − β)²(1 + β), K_p = 0.5(1 − β)³; per report, with Δt the time
   since the last fused report, predict ``p̂ += v̂Δt + ½âΔt², v̂ += âΔt`` and
   correct with ``e = z − p̂``: ``p̂ += G_p e, v̂ += (H_p/Δt) e,
   â += (2K_p/Δt²) e``, then |â| ≤ 20 m/s²;
2. predicts the estimate to the control time and passes it through a
   **second-order smoothing** filter (ω_n = 1 rad/s, ζ = 0.707,
   ``p̈_f = ω_n²(p̂ − p_f) + 2ζω_n(v̂ − v_f)``, solved exactly over each step);
3. updates the **target course** from the smoothed velocity, only when its
   horizontal speed exceeds 1 m/s;
4. moves the **orbit angle** θ toward course + FA along a jerk-limited
   profile (:class:`OrbitAngleProfile`; J = 4/d rad/s³, A = 2/d rad/s²,
   V = FLW_TGT_MAX_VEL/d rad/s), so a change of follow angle travels
   *around* the target at distance d instead of cutting across it;
5. forms PX4's set-points ``p_sp = p_f + d[cosθ, sinθ, 0] − [0, 0, h]`` and
   ``v_sp = v_f + dθ̇[−sinθ, cosθ, 0]`` and, because flexfollow's interface
   is a single velocity set-point, closes PX4's position loop here:
   ``ν = v_sp + K (p_sp − p)``, K = diag(MPC_XY_P, MPC_XY_P, MPC_Z_P) =
   diag(0.95, 0.95, 1.0), PX4's default position-controller P gains;
6. |ν| ≤ u_max (scaled, direction kept); no data for 3 s → status ``lost``,
   ν = 0 (PX4 flags the estimate stale after 3 s, zeroes its velocity and
   acceleration, holds its position, and the vehicle holds position; with a
   velocity interface "hold" is ν = 0).

Formation → PX4 parameters (:meth:`PX4FollowTargetParams.with_formation`):
FLW_TGT_FA = Ψ wrapped to (−180°, 180°] (both are clockwise from the
target's course, 180° = behind), FLW_TGT_DST d = D cosΦ, FLW_TGT_HT
h = D sinΦ (PX4's "3-D tracking" altitude mode: h above the target).

Simplifications, all documented where they act:

* PX4 fuses a report when it arrives; here it is fused at its stamp (its
  time of validity) and the estimate is predicted to the control time, so
  this baseline gets the same timing information as the paper's follower.
  Reports stamped less than 20 ms (PX4's 50 Hz task period) after the last
  fused one are not fused (the gains divide by Δt);
  ``estimator.fusion_skipped``
  counts them.
* Reports with a coordinate beyond 1e9 m or a velocity beyond 1e6 m/s are
  refused as ``non_finite`` (the filter's arithmetic would overflow).
* The course is unknown until the smoothed target first moves faster than
  1 m/s; until then θ stays at the vehicle's bearing from the target (the
  vehicle keeps its side instead of jumping to an arbitrary one).
* The filter restarts from the first report after a gap longer than the
  timeout (PX4 would keep fusing from the held position); the smoothing
  filter and θ (from the vehicle's bearing) restart with it.
* The jerk-limited profile is a cascade of square-root shapers evaluated at
  50 Hz sub-steps (see :class:`OrbitAngleProfile`), not PX4's
  trajectory generator; it keeps the same three limits.
* PX4's gimbal, yaw, terrain and emergency-ascent logic are left out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from flexfollow import _checks
from flexfollow.angles import wrap_deg, wrap_pi
from flexfollow.baselines.common import (
    DEFAULT_STALE_AFTER,
    DEFAULT_TIMEOUT,
    ZERO,
    BaselineController,
    LeaderTrack,
    Projected,
    TimeCorrection,
    Vec3,
    checked_params,
)
from flexfollow.estimation import MeasurementVerdict
from flexfollow.parameters import Formation, Limits
from flexfollow.state import LeaderMeasurement

UPSTREAM = "PX4 v1.14, flight_mode_manager/tasks/AutoFollowTarget"
"""The upstream version this module describes."""

MAX_TARGET_ACCELERATION = 20.0
"""|â| bound of the target estimator [m/s²] (PX4 constant)."""
SMOOTHING_NATURAL_FREQUENCY = 1.0
"""ω_n of the second-order smoothing of the target estimate [rad/s] (PX4 constant)."""
SMOOTHING_DAMPING = 0.707
"""ζ of the second-order smoothing (PX4 constant)."""
COURSE_MIN_SPEED = 1.0
"""[m/s]: the target course is updated only above this smoothed speed (PX4 constant)."""
ORBIT_TANGENTIAL_JERK = 4.0
"""[m/s³]: J = 4/d rad/s³ on the orbit angle (PX4 constant)."""
ORBIT_TANGENTIAL_ACCELERATION = 2.0
"""[m/s²]: A = 2/d rad/s² on the orbit angle (PX4 constant)."""
TASK_PERIOD = 0.02
"""[s]: PX4's flight-task period (50 Hz): orbit sub-step, minimum fusion interval."""
MAX_REPORT_POSITION = 1e9
"""[m]: reports with a larger coordinate are refused (``non_finite``)."""
MAX_REPORT_VELOCITY = 1e6
"""[m/s]: reports with a larger velocity component are refused (``non_finite``)."""

_MAX_ORBIT_SUBSTEPS = 500  # 10 s of 50 Hz steps; a longer step completes the profile at once
_ORBIT_K_ANGLE = 0.8  # [1/s] angle error → rate demand (linear part of the shaper)
_ORBIT_K_RATE = 4.0  # [1/s] rate error → acceleration demand
_ORBIT_K_ACCEL = 15.0  # [1/s] acceleration error → jerk
_ORBIT_MARGIN = 0.7  # fraction of A (of J) the braking shapers plan with


def alpha_beta_gamma_gains(responsiveness: float) -> tuple[float, float, float]:
    """(G_p, H_p, K_p) of PX4's target estimator for FLW_TGT_RS = ``responsiveness``.

    β = RS^(1/3); G_p = 1 − β³, H_p = 1.5(1 − β)²(1 + β), K_p = 0.5(1 − β)³
    (the critically damped α-β-γ filter with discount factor β). RS = 0
    gives the dead-beat gains (1, 1.5, 0.5); the gains fall to 0 as RS → 1,
    and RS = 1 (every gain 0: the estimate would never see a report) is
    refused. Lower RS is *more* responsive, as PX4 documents it.
    """
    rs = _checks.between("FLW_TGT_RS (responsiveness)", responsiveness, 0.0, 1.0)
    if rs == 1.0:
        raise ValueError(
            "FLW_TGT_RS (responsiveness) must be < 1: at 1 every estimator gain is 0, got 1.0"
        )
    beta = rs ** (1.0 / 3.0)
    one = 1.0 - beta
    return 1.0 - beta * beta * beta, 1.5 * one * one * (1.0 + beta), 0.5 * one * one * one


@dataclass(frozen=True)
class PX4FollowTargetParams:
    """PX4 Follow-Target parameters (upstream names and defaults, PX4 v1.14).

    The geometry fields (``distance``, ``height``, ``follow_angle_deg``) are
    overwritten from the controller's :class:`~flexfollow.Formation`
    (:meth:`with_formation`); use :meth:`PX4FollowTarget.from_params` to
    configure from PX4 values instead.

    Attributes:
        distance: FLW_TGT_DST [m], ≥ 0: horizontal distance to the target (8).
        height: FLW_TGT_HT [m]: height above the target (8; negative: below).
        follow_angle_deg: FLW_TGT_FA [deg] in [−180, 180]: where around the
            target to fly, clockwise from its course: 0 ahead, 90 right,
            180 behind (180).
        max_velocity: FLW_TGT_MAX_VEL [m/s], > 0: largest tangential speed
            of the orbit-angle profile (5).
        responsiveness: FLW_TGT_RS in [0, 1): estimator responsiveness,
            lower = more responsive (0.1); see :func:`alpha_beta_gamma_gains`.
        position_gain: MPC_XY_P [1/s], ≥ 0: horizontal position gain of
            PX4's position controller, used for ν (0.95).
        vertical_gain: MPC_Z_P [1/s], ≥ 0: vertical position gain (1.0).
        timeout: [s], > 0: estimate stale / leader lost after this long
            without data (PX4 constant, 3 s).
        stale_after: [s] in [0, timeout]: after this long the status reads
            ``predicting`` (flexfollow's status convention only).
    """

    distance: float = 8.0
    height: float = 8.0
    follow_angle_deg: float = 180.0
    max_velocity: float = 5.0
    responsiveness: float = 0.1
    position_gain: float = 0.95
    vertical_gain: float = 1.0
    timeout: float = DEFAULT_TIMEOUT
    stale_after: float = DEFAULT_STALE_AFTER

    def __post_init__(self) -> None:
        w = "PX4FollowTargetParams"
        checked = {
            "distance": _checks.at_least(f"{w}.distance (FLW_TGT_DST)", self.distance, 0.0),
            "height": _checks.finite(f"{w}.height (FLW_TGT_HT)", self.height),
            "follow_angle_deg": _checks.between(
                f"{w}.follow_angle_deg (FLW_TGT_FA)", self.follow_angle_deg, -180.0, 180.0
            ),
            "max_velocity": _checks.at_least(
                f"{w}.max_velocity (FLW_TGT_MAX_VEL)", self.max_velocity, 0.0, strict=True
            ),
            "position_gain": _checks.at_least(
                f"{w}.position_gain (MPC_XY_P)", self.position_gain, 0.0
            ),
            "vertical_gain": _checks.at_least(
                f"{w}.vertical_gain (MPC_Z_P)", self.vertical_gain, 0.0
            ),
            "timeout": _checks.at_least(f"{w}.timeout", self.timeout, 0.0, strict=True),
        }
        checked["stale_after"] = _checks.between(
            f"{w}.stale_after", self.stale_after, 0.0, checked["timeout"]
        )
        alpha_beta_gamma_gains(self.responsiveness)  # validates FLW_TGT_RS
        checked["responsiveness"] = float(self.responsiveness)
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    @property
    def gains(self) -> tuple[float, float, float]:
        """(G_p, H_p, K_p) for this FLW_TGT_RS."""
        return alpha_beta_gamma_gains(self.responsiveness)

    def with_formation(self, formation: Formation) -> PX4FollowTargetParams:
        """These parameters with DST, HT and FA taken from ``formation``.

        FA = Ψ wrapped to (−180°, 180°], d = D cosΦ, h = D sinΦ.
        """
        if not isinstance(formation, Formation):
            raise TypeError(f"formation must be a Formation, got {type(formation).__name__}")
        phi = formation.elevation
        fa = float(wrap_deg(formation.bearing_deg))
        return replace(
            self,
            distance=formation.distance * math.cos(phi),
            height=formation.distance * math.sin(phi),
            follow_angle_deg=fa,
        )

    def to_formation(self) -> Formation:
        """The :class:`~flexfollow.Formation` these DST, HT, FA describe (inverse mapping)."""
        return Formation(
            math.hypot(self.distance, self.height),
            self.follow_angle_deg,
            math.degrees(math.atan2(self.height, self.distance)),
        )


class AlphaBetaGammaEstimator:
    """PX4's α-β-γ target estimator, per NED axis with shared gains (Python floats).

    State (p̂, v̂, â) at the stamp of the last fused report. :meth:`fuse`
    predicts by Δt = stamp − last stamp and corrects with the position
    innovation (see the module docs); |â| is then bounded by 20 m/s².
    The first report (or :meth:`start`) initialises p̂ = z, v̂ = the reported
    velocity (0 if none), â = 0. Reported velocities are otherwise not used:
    the upstream estimator as described fuses positions.
    """

    def __init__(self, responsiveness: float = 0.1) -> None:
        self.gains = alpha_beta_gamma_gains(responsiveness)
        self.fusion_skipped = 0
        """Reports closer than :data:`TASK_PERIOD` to the last fused one (not fused)."""
        self.reset()

    def reset(self) -> None:
        self.stamp: float | None = None
        self.position: Vec3 = ZERO
        self.velocity: Vec3 = ZERO
        self.acceleration: Vec3 = ZERO

    def start(self, stamp: float, position: Vec3, velocity: Vec3 | None) -> None:
        self.stamp = stamp
        self.position = position
        self.velocity = ZERO if velocity is None else velocity
        self.acceleration = ZERO

    def fuse(self, stamp: float, position: Vec3, velocity: Vec3 | None = None) -> bool:
        """Fuse one position report (True) or skip it (False: too close, or older)."""
        if self.stamp is None:
            self.start(stamp, position, velocity)
            return True
        dt = stamp - self.stamp
        if dt < TASK_PERIOD:
            self.fusion_skipped += 1
            return False
        g, h, k = self.gains
        hv, ka = h / dt, 2.0 * k / (dt * dt)
        p, v, a = self.position, self.velocity, self.acceleration
        half = 0.5 * dt * dt
        new_p, new_v, new_a = [], [], []
        for i in range(3):
            pp = p[i] + v[i] * dt + a[i] * half
            e = position[i] - pp
            new_p.append(pp + g * e)
            new_v.append(v[i] + a[i] * dt + hv * e)
            new_a.append(a[i] + ka * e)
        ax, ay, az = new_a
        na = math.hypot(ax, ay, az)
        if na > MAX_TARGET_ACCELERATION:
            s = MAX_TARGET_ACCELERATION / na
            ax, ay, az = ax * s, ay * s, az * s
        self.stamp = stamp
        self.position = (new_p[0], new_p[1], new_p[2])
        self.velocity = (new_v[0], new_v[1], new_v[2])
        self.acceleration = (ax, ay, az)
        return True

    def mark_stale(self) -> None:
        """PX4's stale estimate: velocity and acceleration zeroed, position held."""
        self.velocity = ZERO
        self.acceleration = ZERO

    def predict(self, t: float) -> tuple[Vec3, Vec3, Vec3]:
        """(p̂, v̂, â) at time ``t`` under the constant-acceleration model (state unchanged)."""
        tau = t - (self.stamp if self.stamp is not None else t)
        half = 0.5 * tau * tau
        (px, py, pz), (vx, vy, vz), (ax, ay, az) = self.position, self.velocity, self.acceleration
        return (
            (px + vx * tau + ax * half, py + vy * tau + ay * half, pz + vz * tau + az * half),
            (vx + ax * tau, vy + ay * tau, vz + az * tau),
            (ax, ay, az),
        )


_OMEGA_D = SMOOTHING_NATURAL_FREQUENCY * math.sqrt(1.0 - SMOOTHING_DAMPING * SMOOTHING_DAMPING)


def second_order_smoothing(
    position: Vec3, velocity: Vec3, r0: Vec3, rd0: Vec3, acc: Vec3, dt: float
) -> tuple[Vec3, Vec3]:
    """PX4's smoothing of the target estimate, advanced exactly by ``dt`` [s].

    ``p̈_f = ω_n²(r − p_f) + 2ζω_n(ṙ − ṗ_f)`` (ω_n = 1 rad/s, ζ = 0.707) from
    (p_f, ṗ_f) = (``position``, ``velocity``), for the estimate's own
    constant-acceleration trajectory r(τ) = r0 + rd0 τ + ½ acc τ². The error
    e = r − p_f then obeys ë + 2ζω_n ė + ω_n² e = acc, so e is acc/ω_n² plus
    a damped oscillation at ω_d = ω_n √(1 − ζ²): closed form, any ``dt``.
    Returns the new (p_f, ṗ_f).
    """
    wn, zw, wd = (
        SMOOTHING_NATURAL_FREQUENCY,
        SMOOTHING_DAMPING * SMOOTHING_NATURAL_FREQUENCY,
        _OMEGA_D,
    )
    decay = math.exp(-zw * dt)
    co, si = decay * math.cos(wd * dt), decay * math.sin(wd * dt)
    inv_w2 = 1.0 / (wn * wn)
    half = 0.5 * dt * dt
    p_out, v_out = [], []
    for i in range(3):
        ep = acc[i] * inv_w2
        c1 = r0[i] - position[i] - ep
        c2 = (rd0[i] - velocity[i] + zw * c1) / wd
        e = ep + c1 * co + c2 * si
        ed = (wd * c2 - zw * c1) * co - (wd * c1 + zw * c2) * si
        p_out.append(r0[i] + rd0[i] * dt + acc[i] * half - e)
        v_out.append(rd0[i] + acc[i] * dt - ed)
    return (p_out[0], p_out[1], p_out[2]), (v_out[0], v_out[1], v_out[2])


class OrbitAngleProfile:
    """The orbit angle θ [rad] moved toward a target angle under rate, acceleration
    and jerk limits (|θ̇| ≤ V, |θ̈| ≤ A, |θ⃛| ≤ J).

    Each sub-step (≤ :data:`TASK_PERIOD`) the wrapped angle error is shaped
    into a rate demand (linear gain 0.8/s near the target, the square-root
    braking curve for 0.7·A farther out, capped at V), the rate error into
    an acceleration demand (gain 4/s, square-root curve for 0.7·J, capped
    at A), and the acceleration error into a jerk (gain 15/s, capped at J
    and so that |θ̈| stays ≤ A). θ then advances exactly as a cubic with
    that constant jerk, so θ̈ and θ⃛ stay within their limits by
    construction; θ̇ overshoots V by less than 0.1 %. From rest, the target
    is reached the short way round without overshoot (the gains were tuned
    for that over d = 1-50 m and steps up to 180°; tests check it).
    """

    def __init__(self, angle: float = 0.0) -> None:
        self.reset(angle)

    def reset(self, angle: float) -> None:
        """θ = ``angle`` at rest."""
        self.angle = wrap_pi(angle)
        self.rate = 0.0
        self.acceleration = 0.0
        self.jerk = 0.0

    def advance(self, target: float, dt: float, v_max: float, a_max: float, j_max: float) -> None:
        """Move toward ``target`` [rad] for ``dt`` [s] (V, A, J in rad/s, rad/s², rad/s³)."""
        if not dt > 0.0:
            return
        n = math.ceil(dt / TASK_PERIOD)
        if n > _MAX_ORBIT_SUBSTEPS or not math.isfinite(v_max + a_max + j_max):
            self.reset(target)  # a long gap: the profile would have completed
            return
        h = dt / n
        k_j = min(_ORBIT_K_ACCEL, 1.0 / h)
        a_b, j_b = _ORBIT_MARGIN * a_max, _ORBIT_MARGIN * j_max
        th, v, a, j = self.angle, self.rate, self.acceleration, self.jerk
        for _ in range(n):
            e = wrap_pi(target - th)
            if abs(e) < 1e-12 and abs(v) < 1e-12 and abs(a) < 1e-12:
                th, v, a, j = target, 0.0, 0.0, 0.0
                break
            v_des = math.copysign(min(v_max, _shape(abs(e), _ORBIT_K_ANGLE, a_b)), e)
            ev = v_des - v
            a_des = math.copysign(min(a_max, _shape(abs(ev), _ORBIT_K_RATE, j_b)), ev)
            j = (a_des - a) * k_j
            j = j_max if j > j_max else (-j_max if j < -j_max else j)
            a_next = a + j * h
            if a_next > a_max:
                j = (a_max - a) / h
            elif a_next < -a_max:
                j = (-a_max - a) / h
            th += h * (v + h * (0.5 * a + h * j / 6.0))
            v += h * (a + 0.5 * h * j)
            a = a_max if a + j * h > a_max else (-a_max if a + j * h < -a_max else a + j * h)
        self.angle, self.rate, self.acceleration, self.jerk = wrap_pi(th), v, a, j


def _shape(x: float, k: float, limit: float) -> float:
    """Square-root shaper (x ≥ 0): k·x up to x = limit/k², then √(2·limit·(x − limit/(2k²)))."""
    if k * k * x <= limit:
        return k * x
    return math.sqrt(2.0 * limit * (x - limit / (2.0 * k * k)))


class _FusingTrack(LeaderTrack):
    """LeaderTrack that also fuses every accepted report into the α-β-γ estimator."""

    def __init__(self, estimator: AlphaBetaGammaEstimator, *, timeout: float, where: str) -> None:
        self.estimator = estimator
        self.restarted = False
        """Set when a report (re)started the track; the controller re-initialises."""
        super().__init__(timeout=timeout, where=where)

    def reset(self) -> None:
        super().reset()
        self.estimator.reset()
        self.restarted = True

    def add(
        self, m: LeaderMeasurement, t: float, correct: TimeCorrection | None = None
    ) -> MeasurementVerdict:
        if not _within_bounds(m):
            return MeasurementVerdict.NON_FINITE
        verdict = super().add(m, t, correct)
        if verdict is MeasurementVerdict.INITIALISED or verdict is MeasurementVerdict.ACCEPTED:
            p = m.position.tolist()
            v = None if m.velocity is None else m.velocity.tolist()
            pos = (p[0], p[1], p[2])
            vel = None if v is None else (v[0], v[1], v[2])
            if verdict is MeasurementVerdict.INITIALISED:
                self.estimator.start(m.stamp, pos, vel)
                self.restarted = True
            else:
                self.estimator.fuse(m.stamp, pos, vel)
        return verdict


def _within_bounds(m: LeaderMeasurement) -> bool:
    """False for numbers the filters' arithmetic cannot carry (NaN is left to LeaderTrack)."""
    x, y, z = m.position.tolist()
    if abs(x) > MAX_REPORT_POSITION or abs(y) > MAX_REPORT_POSITION:
        return False
    if abs(z) > MAX_REPORT_POSITION:
        return False
    if m.velocity is not None:
        u, v, w = m.velocity.tolist()
        lim = MAX_REPORT_VELOCITY
        if abs(u) > lim or abs(v) > lim or abs(w) > lim:
            return False
    return True


class PX4FollowTarget(BaselineController):
    """PX4 Follow-Target (PX4 v1.14 AutoFollowTarget) as a flexfollow controller.

    See the module docs for the pipeline and the simplifications. Interface
    as every baseline: ``update(t, own, leader) -> Command``, ``formation``,
    ``limits``, ``planar``, :meth:`set_formation`, ``counts`` (what was done
    with each report), ``non_finite_commands``, ``target`` (the position
    set-point p_sp). Internals for plots and tests: ``estimator``,
    ``smoothed_position`` / ``smoothed_velocity``, ``course``, ``orbit``
    (θ, θ̇, θ̈, θ⃛), ``position_setpoint``, ``velocity_setpoint``.

    Args:
        formation: D, Ψ, Φ; mapped to FLW_TGT_DST, FLW_TGT_FA, FLW_TGT_HT.
        limits: u_max bounds |ν| (u_min unused: a multirotor may hover).
        params: the other PX4 parameters (:class:`PX4FollowTargetParams`);
            its geometry fields are replaced from ``formation``.
        planar: surface vehicle: z ignored, ν_z = 0.
    """

    where = "PX4FollowTarget"

    def __init__(
        self,
        formation: Formation,
        limits: Limits,
        params: PX4FollowTargetParams | None = None,
        *,
        planar: bool = False,
    ) -> None:
        params = checked_params(self.where, params, PX4FollowTargetParams)
        self.params = params
        self.estimator = AlphaBetaGammaEstimator(params.responsiveness)
        self.orbit = OrbitAngleProfile()
        self.smoothed_position: Vec3 | None = None
        self.smoothed_velocity: Vec3 = ZERO
        self.course: float | None = None
        """The target course [rad] (None until the smoothed speed first exceeds 1 m/s)."""
        self.position_setpoint: Vec3 | None = None
        self.velocity_setpoint: Vec3 | None = None
        super().__init__(
            formation,
            limits,
            planar=planar,
            timeout=params.timeout,
            stale_after=params.stale_after,
            prefer_heading=False,
        )
        self._fusing = _FusingTrack(self.estimator, timeout=self.timeout, where=self.where)
        self.track = self._fusing

    @classmethod
    def from_params(
        cls, params: PX4FollowTargetParams, limits: Limits, *, planar: bool = False
    ) -> PX4FollowTarget:
        """Configure from PX4 values: the formation is ``params.to_formation()``."""
        if not isinstance(params, PX4FollowTargetParams):
            raise TypeError(
                f"PX4FollowTarget: params must be PX4FollowTargetParams, got {params!r}"
            )
        return cls(params.to_formation(), limits, params, planar=planar)

    # -- hooks -------------------------------------------------------------------------
    def _formation_changed(self) -> None:
        # θ keeps its state: a new FA is reached along the jerk-limited profile.
        self.params = self.params.with_formation(self.formation)

    def _on_lost(self) -> None:
        if self.estimator.stamp is not None:
            self.estimator.mark_stale()
        self.smoothed_position = None  # smoothing and θ restart with the next report
        self.position_setpoint = None
        self.velocity_setpoint = None

    def _velocity(self, t: float, dt: float, own: Vec3, leader: Projected) -> Vec3:
        track = self._fusing
        prm = self.params
        d = prm.distance
        est = self.estimator
        r_now, rd_now, acc = est.predict(t)  # acc: â, constant between reports
        pf = self.smoothed_position
        if pf is None or track.restarted:
            track.restarted = False
            pf, vf = r_now, rd_now
            self.course = None
            bx, by = own[0] - pf[0], own[1] - pf[1]
            self.orbit.reset(math.atan2(by, bx) if math.hypot(bx, by) > 1e-9 else 0.0)
        else:
            if dt > 0.0:
                r0, rd0, _ = est.predict(t - dt)
                pf, vf = second_order_smoothing(pf, self.smoothed_velocity, r0, rd0, acc, dt)
            else:
                vf = self.smoothed_velocity
        self.smoothed_position, self.smoothed_velocity = pf, vf
        vfx, vfy, vfz = vf
        if math.hypot(vfx, vfy) > COURSE_MIN_SPEED:
            self.course = math.atan2(vfy, vfx)

        orbit = self.orbit
        goal = (
            orbit.angle if self.course is None else self.course + math.radians(prm.follow_angle_deg)
        )
        if d > 1e-6:
            orbit.advance(
                goal,
                dt,
                prm.max_velocity / d,
                ORBIT_TANGENTIAL_ACCELERATION / d,
                ORBIT_TANGENTIAL_JERK / d,
            )
        else:
            orbit.reset(goal)  # no radius: the angle has no geometric meaning
        c, s = math.cos(orbit.angle), math.sin(orbit.angle)
        w = d * orbit.rate
        if self.planar:  # z ignored
            psp = (pf[0] + d * c, pf[1] + d * s, 0.0)
            vsp = (vfx - w * s, vfy + w * c, 0.0)
        else:
            psp = (pf[0] + d * c, pf[1] + d * s, pf[2] - prm.height)
            vsp = (vfx - w * s, vfy + w * c, vfz)
        self.position_setpoint, self.velocity_setpoint = psp, vsp
        self.target = psp
        kxy, kz = prm.position_gain, prm.vertical_gain
        vz = 0.0 if self.planar else vsp[2] + kz * (psp[2] - own[2])
        return (vsp[0] + kxy * (psp[0] - own[0]), vsp[1] + kxy * (psp[1] - own[1]), vz)
