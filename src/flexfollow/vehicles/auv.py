"""REMUS-100-like AUV: a reduced model and its speed / heading / depth autopilots.

Model (NED, SI), state ``x`` (11,) = (n, e, d, ψ, θ, u, r, q, n_p, δ_r, δ_s)::

    ṅ_p = (sat(n_c) − n_p) / T_n                       propeller [rpm], 0 ≤ n_c ≤ 1525
    u̇   = (k_n n_p − u) / T_u + F_x / m                 surge speed through the water
    δ̇_r = (sat(δ_r,c) − δ_r) / T_δ,  δ̇_s likewise      rudder, stern planes (±15°)
    ṙ   = (K s δ_r − r) / T                             Nomoto yaw, s = u / U_ref
    ψ̇   = r
    q̇   = −2ζω q − ω² sin θ + b s|s| δ_s                pitch: BG restoring + planes
    θ̇   = q
    ṗ   = u (cos θ cos ψ, cos θ sin ψ, −sin θ) + v_c     kinematics with current v_c

Positive δ_r turns to starboard (r > 0); positive δ_s pitches the nose up
(θ > 0), which makes the vehicle climb (ḋ < 0). Sway and heave velocities,
roll and the Munk moment are neglected: a reduced model that reproduces the
published autopilot response times, not a 6-DOF hull.

Parameters and their sources:

* k_n = 0.00167 m/s per rpm, n ≤ 1525 rpm, T_n = 1 s, rudder and stern planes
  ±15° with T_δ = 0.1 s, Nomoto K = 0.25 1/s, T = 1 s at U_ref = 2.5 m/s
  (the project's vehicle notes after Fossen's PythonVehicleSimulator
  ``remus100.py``: 2.5 m/s at 1525 rpm, K_nomoto = 5/20, T_nomoto = 1).
* K scales with s = u/U_ref (rudder moment ∝ U², yaw damping ∝ U: Nomoto's
  K ∝ U/L) so the vehicle cannot turn when it does not move; T is kept
  constant. Plane authority scales with U² (lift ∝ U²).
* T_u = 1 s: the linearisation at 2.5 m/s of ``remus100.py``'s drag (C_d 0.42
  on π·0.095² m²) and advance-ratio propeller thrust gives ≈ 0.6 s, at 1 m/s
  ≈ 1.1 s; 1 s is a round middle value (our choice).
* ω = 0.90 rad/s, ζ = 0.8, b = 2.40 rad/s² per rad at U_ref: pitch natural
  frequency √(W·BG/M₅₅) with BG = 0.02 m and M₅₅ = I_y + m BG² + k′ I_y ≈
  7.47 kg m² (Lamb's k-factor), ζ_pitch = 0.8, and the stern-plane moment
  x_s · ½ρU²·A_s·C_L = 0.8 · ½·1026·U²·0.01·0.7 divided by M₅₅ — all from
  ``remus100.py``'s spheroid data (L 1.6 m, Ø 0.19 m, ≈ 31 kg).
* m = 31.9 kg (rigid body + surge added mass), used only for Environment.force.

Autopilot (:class:`Remus100Autopilot`), after the structure of
``remus100.py``'s ``depthHeadingAutopilot``:

* speed: u_d = clamp(|ν_xy|, min_speed, max_speed) mapped through the inverse
  rpm map, n_c = u_d / k_n (the model's steady speed is exactly k_n n). The
  minimum speed is 0.5 m/s (our choice: a torpedo AUV cannot hover and loses
  depth and heading authority as U → 0); ground speed is not fed back, so a
  current does not make the AUV stop or race (the guidance closes the
  position loop).
* heading: ψ_d = course through a third-order critically-damped reference
  model (ω_d = 0.1 rad/s, r_max = 5°/s, as ``remus100.py``), then a PID with
  Nomoto feed-forward, δ_r = [(T ṙ_d + r_d)/K − K_p e − K_d (r − r_d) − K_i∫e]/s.
  K_p = 1, K_i = 0.05, K_d = 0 is Fossen's PID pole placement (ω_n = 0.5,
  ζ = 1) for m = T/K, d = 1/K.
* depth: an outer loop gives the depth-rate demand ẇ = ż_d + λ(z_d − z) +
  K_i∫(z_d − z), mapped to a pitch set-point θ_d = −asin(ẇ/u) limited to
  ±θ_max = 15° (this rate-limits the depth) and to 80 % of the pitch the
  planes can hold against the restoring moment at the current speed (plane
  authority ∝ U²: at 0.5 m/s that is only ≈ 1.5°, so depth changes are slow
  near the minimum speed; at ≥ 1.5 m/s θ_max binds); an inner pitch PD with
  restoring-moment feed-forward turns θ_d into δ_s. For a depth step the
  target passes a first-order reference filter with time constant 50 s
  (``remus100.py``'s ω = 0.02 rad/s); the filter alone takes 115 s to 90 %,
  and the depth loop tracks it closely (feed-forward of ż_d).
* Command mapping (:meth:`Remus100Autopilot.command`): heading = course,
  speed as above, and the vertical rate is integrated into a depth set-point
  (z_sp += ν_z dt, with ν_z limited to what θ_max allows at the current speed,
  z_sp kept within ±``depth_lead`` = 2 m of the actual depth and inside
  [0, max_depth = 100 m]) tracked with ν_z as feed-forward; the reference
  filter is bypassed so a guidance law's rate demand is not delayed by 50 s.
  :meth:`Remus100Autopilot.track` takes explicit speed / heading / depth
  set-points (a depth step goes through the reference filter).

Response (measured in tests/vehicles/test_auv.py at 2.5 m/s, the reference
runs' 1525 rpm): 90 % of a 50° heading step after 53 s and of a 30 m depth
step after 115 s, against the PythonVehicleSimulator remus100 reference times
of ≈ 56 s and ≈ 110 s. Heading and depth loops are gain-scheduled on the
estimated speed (rudder ∝ 1/s, planes ∝ 1/s²), so the heading time holds
down to ≈ 1 m/s; depth changes slow down below ≈ 1.5 m/s (plane authority).

The autopilot sees only :class:`~flexfollow.state.VehicleState` (no pitch, no
propeller rpm): it estimates the through-water speed by running the model's
rpm and surge lags on its own commands, the pitch from the climb angle
θ ≈ asin(−v_d / u) (exact for this model without heave velocity and vertical
current) and q by a filtered difference.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from flexfollow import _checks
from flexfollow.angles import wrap_pi
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.base import Environment, NativeKernel, Vehicle
from flexfollow.vehicles.reference import HeadingReference

FloatArray = _checks.FloatArray

_TWO_PI = 2.0 * math.pi

SOURCE = (
    "REMUS 100 after Fossen's PythonVehicleSimulator remus100.py (2.5 m/s at 1525 rpm, "
    "T_n 1 s, Nomoto K 0.25 / T 1 s, planes +-15 deg with T_delta 0.1 s, pitch data from its "
    "spheroid model); reduced model and autopilot tuning are flexfollow's"
)


@dataclass(frozen=True)
class AUVParams:
    """Parameters of the reduced REMUS-100-like AUV model (see the module docstring).

    Attributes:
        speed_per_rpm: k_n [m/s per rpm], steady surge speed per propeller rpm.
        rpm_max: propeller limit [rpm] (forward only; no reverse thrust).
        t_rpm: propeller time constant T_n [s].
        t_surge: surge time constant T_u [s].
        nomoto_k: Nomoto gain K [1/s] at ``u_ref``.
        nomoto_t: Nomoto time constant T [s].
        u_ref: speed [m/s] at which K and the plane gain are given.
        rudder_max_deg: rudder limit [deg]; plane_max_deg: stern-plane limit [deg].
        t_fin: fin (rudder and plane) time constant T_δ [s].
        pitch_omega: pitch natural frequency ω [rad/s].
        pitch_zeta: pitch damping ratio ζ.
        plane_gain: b [rad/s² per rad of δ_s] at ``u_ref``.
        mass: surge mass including added mass [kg], for ``Environment.force``.
        tow_point: (3,) body point [m] where ``Environment.force`` acts (the tail).
    """

    speed_per_rpm: float = 0.00167
    rpm_max: float = 1525.0
    t_rpm: float = 1.0
    t_surge: float = 1.0
    nomoto_k: float = 0.25
    nomoto_t: float = 1.0
    u_ref: float = 2.5
    rudder_max_deg: float = 15.0
    plane_max_deg: float = 15.0
    t_fin: float = 0.1
    pitch_omega: float = 0.90
    pitch_zeta: float = 0.8
    plane_gain: float = 2.40
    mass: float = 31.9
    tow_point: FloatArray = field(default_factory=lambda: np.array([-0.8, 0.0, 0.0]))

    rudder_max: float = field(init=False, repr=False, compare=False, default=0.0)
    """Rudder limit [rad]."""
    plane_max: float = field(init=False, repr=False, compare=False, default=0.0)
    """Stern-plane limit [rad]."""

    def __post_init__(self) -> None:
        name = type(self).__name__
        for f in (
            "speed_per_rpm",
            "rpm_max",
            "t_rpm",
            "t_surge",
            "nomoto_k",
            "nomoto_t",
            "u_ref",
            "t_fin",
            "pitch_omega",
            "plane_gain",
            "mass",
        ):
            object.__setattr__(
                self, f, _checks.at_least(f"{name}.{f}", getattr(self, f), 0.0, strict=True)
            )
        for f in ("rudder_max_deg", "plane_max_deg"):
            value = _checks.finite(f"{name}.{f}", getattr(self, f))
            if not 0.0 < value < 90.0:
                raise ValueError(f"{name}.{f} must lie in (0, 90), got {getattr(self, f)!r}")
            object.__setattr__(self, f, value)
        object.__setattr__(
            self, "pitch_zeta", _checks.at_least(f"{name}.pitch_zeta", self.pitch_zeta, 0.0)
        )
        object.__setattr__(self, "tow_point", _checks.vector(f"{name}.tow_point", self.tow_point))
        object.__setattr__(self, "rudder_max", math.radians(self.rudder_max_deg))
        object.__setattr__(self, "plane_max", math.radians(self.plane_max_deg))

    @property
    def speed_max(self) -> float:
        """Steady speed at full rpm [m/s]."""
        return self.speed_per_rpm * self.rpm_max


REMUS100 = AUVParams()
"""REMUS-100-like parameter set (see the module docstring for sources)."""


def auv_derivative(
    t: float, x: FloatArray, u: FloatArray, env: Environment, p: AUVParams
) -> FloatArray:
    """ẋ = f(t, x, u, env) of the reduced AUV model (see the module docstring).

    ``u`` = (n_c [rpm], δ_r,c [rad], δ_s,c [rad]), saturated here.
    """
    return np.array(auv_derivative_values(t, x.tolist(), u.tolist(), env, p))


def auv_derivative_values(
    t: float, x: Sequence[float], u: Sequence[float], env: Environment, p: AUVParams
) -> tuple[float, ...]:
    """ẋ of :func:`auv_derivative` on plain floats: ``x`` and ``u`` as sequences
    of floats, ẋ as a tuple (:func:`auv_derivative` is this as an array)."""
    _n, _e, _d, psi, th, us, r, q, rpm, dr, ds = x
    nc, drc, dsc = u
    if nc > p.rpm_max:
        nc = p.rpm_max
    elif nc < 0.0:
        nc = 0.0
    lim = p.rudder_max
    if drc > lim:
        drc = lim
    elif drc < -lim:
        drc = -lim
    lim = p.plane_max
    if dsc > lim:
        dsc = lim
    elif dsc < -lim:
        dsc = -lim
    cn, ce, cd = env.current.tolist()
    fn, fe, fd = env.force.tolist()
    cth = math.cos(th)
    sth = math.sin(th)
    cps = math.cos(psi)
    sps = math.sin(psi)
    # Force along the body x axis (lateral components are not modelled).
    fx = (fn * cps + fe * sps) * cth - fd * sth
    s = us / p.u_ref
    w = p.pitch_omega
    inv_tf = 1.0 / p.t_fin
    return (
        us * cth * cps + cn,
        us * cth * sps + ce,
        -us * sth + cd,
        r,
        q,
        (p.speed_per_rpm * rpm - us) / p.t_surge + fx / p.mass,
        (p.nomoto_k * s * dr - r) / p.nomoto_t,
        -2.0 * p.pitch_zeta * w * q - w * w * sth + p.plane_gain * s * abs(s) * ds,
        (nc - rpm) / p.t_rpm,
        (drc - dr) * inv_tf,
        (dsc - ds) * inv_tf,
    )


class AUVModel:
    """:class:`~flexfollow.vehicles.base.VehicleModel` of the reduced AUV."""

    state_names: tuple[str, ...] = (
        "n [m]",
        "e [m]",
        "d [m]",
        "psi [rad]",
        "theta [rad]",
        "u [m/s]",
        "r [rad/s]",
        "q [rad/s]",
        "n_prop [rpm]",
        "delta_r [rad]",
        "delta_s [rad]",
    )
    input_names: tuple[str, ...] = ("n_cmd [rpm]", "delta_r_cmd [rad]", "delta_s_cmd [rad]")

    def __init__(self, params: AUVParams = REMUS100, name: str = "remus100") -> None:
        if not isinstance(params, AUVParams):
            raise TypeError(f"params must be AUVParams, got {type(params).__name__}")
        self.params = params
        self.name = name
        self.tow_point: FloatArray = params.tow_point

    def derivative(self, t: float, x: FloatArray, u: FloatArray, env: Environment) -> FloatArray:
        return auv_derivative(t, x, u, env, self.params)

    def derivative_values(
        self, t: float, x: Sequence[float], u: Sequence[float], env: Environment
    ) -> tuple[float, ...]:
        """ẋ on floats (:class:`~flexfollow.vehicles.base.FloatDerivative`):
        :func:`auv_derivative_values`."""
        return auv_derivative_values(t, x, u, env, self.params)

    def native_kernel(self) -> NativeKernel:
        """The compiled RK4 step (:class:`~flexfollow.vehicles.base.NativeStep`)."""
        p = self.params
        k = (p.rpm_max, p.rudder_max, p.plane_max, p.u_ref, p.pitch_omega, p.t_fin,
             p.speed_per_rpm, p.t_surge, p.mass, p.nomoto_k, p.nomoto_t, p.pitch_zeta,
             p.plane_gain, p.t_rpm)  # fmt: skip
        return NativeKernel("auv_rk4", np.array(k), len(self.state_names))

    def observe(self, x: FloatArray, env: Environment) -> VehicleState:
        n, e, d, psi, th, us, r, *_ = x.tolist()
        cn, ce, cd = env.current.tolist()
        ch = us * math.cos(th)
        return VehicleState.unchecked(
            position=np.array([n, e, d]),
            velocity=np.array(
                [ch * math.cos(psi) + cn, ch * math.sin(psi) + ce, -us * math.sin(th) + cd]
            ),
            heading=psi % _TWO_PI,
            yaw_rate=r,
        )

    def initial_state(
        self, position: FloatArray, heading: float = 0.0, speed: float = 0.0
    ) -> FloatArray:
        """Level, at ``speed`` through the water, propeller trimmed for it (clipped
        to the rpm limit), fins centred."""
        pn, pe, pd = _checks.vector3("position", position)
        psi = _checks.finite("heading", heading)
        spd = _checks.at_least("speed", speed, 0.0)
        rpm = min(spd / self.params.speed_per_rpm, self.params.rpm_max)
        return np.array([pn, pe, pd, psi, 0.0, spd, 0.0, 0.0, rpm, 0.0, 0.0])


@dataclass(frozen=True)
class AUVAutopilotGains:
    """Speed, heading and depth autopilot settings (see the module docstring).

    Attributes:
        min_speed, max_speed: speed set-point range [m/s] (0.5, 2.5).
        ref_omega: heading reference-model natural frequency [rad/s] (0.1).
        ref_rate_max_deg: reference-model yaw-rate limit [deg/s] (5).
        heading_kp, heading_ki, heading_kd: heading PID gains, in rudder
            radians per radian, per radian-second, per rad/s (1.0, 0.05, 0.0).
        heading_int_max_deg: limit of the heading-error integral [deg s] (200).
        depth_tau: time constant of the depth-step reference filter [s] (50).
        depth_lambda: depth error → depth-rate gain λ [1/s] (0.1).
        depth_ki: depth-error integral gain [1/s²] (0.001).
        pitch_max_deg: pitch set-point limit θ_max [deg] (15).
        pitch_kp, pitch_kd: inner pitch loop gains [1/s², 1/s] (1.4, 1.6): the
            pitch loop closes at 1.5 rad/s with ζ = 1 on the model's pitch dynamics.
        depth_lead: how far the integrated depth set-point may lead the depth [m] (2).
        max_depth: deepest depth set-point [m] (REMUS 100 rating, 100).
    """

    min_speed: float = 0.5
    max_speed: float = 2.5
    ref_omega: float = 0.1
    ref_rate_max_deg: float = 5.0
    heading_kp: float = 1.0
    heading_ki: float = 0.05
    heading_kd: float = 0.0
    heading_int_max_deg: float = 200.0
    depth_tau: float = 50.0
    depth_lambda: float = 0.1
    depth_ki: float = 0.001
    pitch_max_deg: float = 15.0
    pitch_kp: float = 1.4
    pitch_kd: float = 1.6
    depth_lead: float = 2.0
    max_depth: float = 100.0

    def __post_init__(self) -> None:
        name = type(self).__name__
        for f in (
            "min_speed",
            "max_speed",
            "ref_omega",
            "ref_rate_max_deg",
            "heading_kp",
            "heading_int_max_deg",
            "depth_tau",
            "depth_lambda",
            "pitch_kp",
            "depth_lead",
            "max_depth",
        ):
            object.__setattr__(
                self, f, _checks.at_least(f"{name}.{f}", getattr(self, f), 0.0, strict=True)
            )
        for f in ("heading_ki", "heading_kd", "depth_ki", "pitch_kd"):
            object.__setattr__(self, f, _checks.at_least(f"{name}.{f}", getattr(self, f), 0.0))
        if self.max_speed < self.min_speed:
            raise ValueError(
                f"{name}.max_speed must be ≥ min_speed ({self.min_speed:g}), got {self.max_speed!r}"
            )
        pm = _checks.finite(f"{name}.pitch_max_deg", self.pitch_max_deg)
        if not 0.0 < pm < 90.0:
            raise ValueError(f"{name}.pitch_max_deg must lie in (0, 90), got {pm!r}")


REMUS100_AUTOPILOT = AUVAutopilotGains()
"""Default autopilot settings for :data:`REMUS100`."""


class Remus100Autopilot:
    """Speed / heading / depth autopilot for :class:`AUVModel`.

    Output ``u`` = (n_c [rpm], δ_r [rad], δ_s [rad]), inside the actuator limits.
    """

    def __init__(
        self, params: AUVParams = REMUS100, gains: AUVAutopilotGains = REMUS100_AUTOPILOT
    ) -> None:
        if gains.max_speed > params.speed_max:
            raise ValueError(
                f"AUVAutopilotGains.max_speed must be ≤ the model's top speed "
                f"{params.speed_max:g} m/s, got {gains.max_speed!r}"
            )
        self.params = params
        self.gains = gains
        self._started = False
        # Heading reference model, (s + ω)³ (ζ = 1, no acceleration limit), and integral.
        self._ref = HeadingReference(gains.ref_omega, where="Remus100Autopilot.reference")
        self._psi_int = 0.0
        # Depth: reference-filter output, set-point, integral.
        self._z_f = 0.0
        self._z_sp = 0.0
        self._z_int = 0.0
        # Through-water speed estimate (propeller and surge lags, as in the model).
        self._rpm_est = 0.0
        self._u_est = 0.0
        # Pitch and pitch-rate estimates.
        self._th_prev: float | None = None
        self._q_f = 0.0
        self._r_ref_max = math.radians(gains.ref_rate_max_deg)
        self._int_max = math.radians(gains.heading_int_max_deg)
        self._sin_pitch_max = math.sin(math.radians(gains.pitch_max_deg))
        self._pitch_max = math.radians(gains.pitch_max_deg)

    def _start(self, state: VehicleState) -> None:
        self._started = True
        vn, ve, vd = state.velocity.tolist()
        spd = math.sqrt(vn * vn + ve * ve + vd * vd)
        self._u_est = spd
        self._rpm_est = min(spd / self.params.speed_per_rpm, self.params.rpm_max)
        self._ref.reset(state.heading)
        z = float(state.position[2])
        self._z_f = z
        self._z_sp = z

    # -- public interface -------------------------------------------------

    def command(self, t: float, dt: float, state: VehicleState, setpoint: Command) -> FloatArray:
        """Map a velocity set-point to actuator commands (see the module docstring)."""
        if not self._started:
            self._start(state)
        g = self.gains
        z = float(state.position[2])
        u_sched = max(self._u_est, g.min_speed)
        w_max = u_sched * self._sin_pitch_limit(u_sched)
        w = min(max(setpoint.vertical_rate, -w_max), w_max)
        zsp = self._z_sp + w * dt
        zsp = min(max(zsp, z - g.depth_lead, 0.0), z + g.depth_lead, g.max_depth)
        if (zsp <= 0.0 and w < 0.0) or (zsp >= g.max_depth and w > 0.0):
            w = 0.0
        self._z_sp = zsp
        self._z_f = zsp
        return self._control(dt, state, setpoint.speed, setpoint.course, zsp, w)

    def track(
        self, dt: float, state: VehicleState, speed: float, heading: float, depth: float
    ) -> FloatArray:
        """Actuator commands for explicit speed [m/s], heading [rad] and depth [m]
        set-points; a depth change passes the first-order reference filter."""
        if not self._started:
            self._start(state)
        g = self.gains
        target = min(max(depth, 0.0), g.max_depth)
        a = 1.0 - math.exp(-dt / g.depth_tau)
        self._z_f += a * (target - self._z_f)
        w = (target - self._z_f) / g.depth_tau
        self._z_sp = self._z_f
        return self._control(dt, state, speed, heading, self._z_f, w)

    # -- the loops ------------------------------------------------------------

    def _control(
        self,
        dt: float,
        state: VehicleState,
        speed: float,
        heading: float,
        z_d: float,
        w_d: float,
    ) -> FloatArray:
        p = self.params
        g = self.gains
        # Speed: inverse rpm map, never below the minimum speed.
        u_d = min(max(speed, g.min_speed), g.max_speed)
        rpm_c = min(u_d / p.speed_per_rpm, p.rpm_max)
        # Through-water speed estimate (exact discretisation of the two lags).
        a_n = 1.0 - math.exp(-dt / p.t_rpm)
        a_u = 1.0 - math.exp(-dt / p.t_surge)
        self._u_est += a_u * (p.speed_per_rpm * self._rpm_est - self._u_est)
        self._rpm_est += a_n * (rpm_c - self._rpm_est)
        u_s = max(self._u_est, g.min_speed)
        s = u_s / p.u_ref

        # Heading: third-order reference model (s + ω)³, rate-limited.
        ref = self._ref
        ref.step(heading, dt, self._r_ref_max)
        psi = state.heading
        r = state.yaw_rate
        e = wrap_pi(psi - ref.psi)
        ff = (p.nomoto_t * ref.accel + ref.rate) / p.nomoto_k
        dr_u = (ff - g.heading_kp * e - g.heading_kd * (r - ref.rate) - self._psi_int) / s
        dr = min(max(dr_u, -p.rudder_max), p.rudder_max)
        if dr == dr_u or (dr_u > dr) == (e > 0.0):  # integrate unless it deepens saturation
            self._psi_int += g.heading_ki * e * dt
            self._psi_int = min(max(self._psi_int, -self._int_max), self._int_max)

        # Depth: depth-rate demand → pitch set-point → stern planes.
        z = float(state.position[2])
        ez = z_d - z
        wc = w_d + g.depth_lambda * ez + self._z_int
        sin_th_d = -wc / u_s
        sin_lim = self._sin_pitch_limit(u_s)
        sat = abs(sin_th_d) >= sin_lim
        if sat:
            sin_th_d = math.copysign(sin_lim, sin_th_d)
        if not sat or (ez * wc < 0.0):
            self._z_int += g.depth_ki * ez * dt
        th_d = math.asin(sin_th_d)
        # Pitch and pitch rate are not in VehicleState: estimate θ from the
        # flight-path angle (no heave velocity in the model) and q by differencing.
        th = self._pitch_estimate(state, u_s)
        q = self._pitch_rate(th, dt)
        w2 = p.pitch_omega * p.pitch_omega
        acc = w2 * sin_th_d + g.pitch_kp * (th_d - th) - g.pitch_kd * q
        ds_u = acc / (p.plane_gain * s * s)
        ds = min(max(ds_u, -p.plane_max), p.plane_max)
        return np.array([rpm_c, dr, ds])

    def _sin_pitch_limit(self, u_s: float) -> float:
        """sin of the largest pitch set-point: θ_max, or 80 % of the steady pitch
        the planes can hold against the restoring moment at this speed."""
        p = self.params
        s = u_s / p.u_ref
        hold = 0.8 * p.plane_gain * s * s * p.plane_max / (p.pitch_omega * p.pitch_omega)
        return min(self._sin_pitch_max, hold)

    def _pitch_estimate(self, state: VehicleState, u_s: float) -> float:
        vd = float(state.velocity[2])
        # Vertical current is not separable from the climb rate; the reduced
        # model has none by default.
        x = -vd / max(self._u_est, u_s)
        return math.asin(min(max(x, -1.0), 1.0))

    def _pitch_rate(self, th: float, dt: float) -> float:
        if self._th_prev is None or dt <= 0.0:
            self._th_prev = th
            return 0.0
        raw = (th - self._th_prev) / dt
        self._th_prev = th
        a = dt / (0.1 + dt)
        self._q_f += a * (raw - self._q_f)
        return self._q_f


def remus100(
    command_delay: float = 0.0,
    params: AUVParams = REMUS100,
    gains: AUVAutopilotGains = REMUS100_AUTOPILOT,
) -> Vehicle:
    """A REMUS-100-like AUV with speed / heading / depth autopilots (3-D)."""
    model = AUVModel(params)
    return Vehicle(
        model=model,
        make_autopilot=lambda: Remus100Autopilot(params, gains),
        command_delay=command_delay,
        planar=False,
        max_speed=gains.max_speed,
        min_speed=gains.min_speed,
        source=SOURCE,
        time_constant=REMUS100_RESPONSE[0],
        course_time_constant=REMUS100_RESPONSE[1],
        # A slow turner that cannot stop (docs/safety.md): the heading reference
        # model's rate limit; the rudder's smallest circle ρ = u_ref/(K δ_max)
        # (Nomoto K ∝ speed, so ρ holds at every speed, ≈ 38 m); ≈ 10 s before a
        # heading step moves (10 % after 1.1/ω_d of the third-order reference).
        turn_rate=math.radians(gains.ref_rate_max_deg),
        turn_radius=params.u_ref / (params.nomoto_k * params.rudder_max),
        turn_delay=REMUS100_TURN_DELAY,
        steers_heading=True,  # the heading loop takes setpoint.course as heading
    )


REMUS100_TURN_DELAY = 10.0
"""[s] before the REMUS-like AUV's heading answers a step (the safety layer's turn delay)."""

REMUS100_RESPONSE = (2.15, 32.5)
"""(τ_u, τ_χ) [s] of the REMUS-100-like AUV behind its autopilot: 63 % of a speed
step 1.25 → 1.875 m/s and of a 30° course step at 1.25 m/s
(tests/vehicles/test_response.py). The heading loop is the slow one."""
