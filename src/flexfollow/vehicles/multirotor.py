"""Point-mass multirotor with a PX4-like velocity loop (3DR Iris defaults).

Model (NED, SI), state ``x`` (11,)::

    ṗ = v
    v̇ = a − (c_D/m) |v − w| (v − w) + F/m          w = wind, F = external force
    ȧ = (sat(a_c) − a) / τ_att                       attitude (thrust-vector) lag
    ψ̇ = r,   ṙ = (sat(r_c) − r) / τ_yaw

``a`` is the acceleration produced by the tilted thrust vector *net of
gravity*: the thrust holds altitude, so gravity and the hover thrust cancel
and the vertical channel is a commanded acceleration like the horizontal
ones. ``sat`` is the actuator envelope, applied inside f:

* horizontal: |a_xy| ≤ min(g tan(MPC_TILTMAX_AIR = 45°), MPC_ACC_HOR_MAX = 5 m/s²)
  = 5 m/s² (PX4 defaults);
* vertical: up to (T/W − 1) g = 8.8 m/s² upward (Iris T/W ≈ 1.9), and down to
  (1 − MPC_THR_MIN · T/W) g = 7.6 m/s² downward (MPC_THR_MIN = 0.12): the
  motors never stop, so the vehicle cannot fall freely;
* yaw rate: |r_c| ≤ MC_YAWRATE_MAX = 200°/s.

Since ``a`` is a first-order lag of a command inside that (convex) envelope,
the produced acceleration never leaves it either.

Drag coefficient: PX4 publishes none; c_D = 0.03 kg/m (c_D = ½ ρ C_d A with
C_d A ≈ 0.05 m² at ρ = 1.225 kg/m³) is our choice. It needs 2.9 m/s² at
12 m/s (MPC_XY_VEL_MAX) — 58 % of the 5 m/s² limit, leaving 2.1 m/s² to
accelerate — and gives a top speed of √(5·1.5/0.03) ≈ 15.8 m/s in calm air.

Autopilot (:class:`MultirotorVelocityAutopilot`): PX4's
``PositionControl::_velocityControl`` — a_c = K_P e + ∫K_I e − K_D v̇ with
the default gains (MPC_XY_VEL_P/I/D_ACC = 1.8 / 0.4 / 0.2, MPC_Z_VEL_P/I/D_ACC
= 4.0 / 2.0 / 0.0), PX4's tracking anti-windup horizontally (integrate
e − (2/K_P)(a_c − sat(a_c))) and conditional integration vertically, v̇ from
the differenced velocity low-passed at MPC_VELD_LP = 5 Hz, and the set-point
limited to MPC_XY_VEL_MAX = 12, MPC_Z_VEL_MAX_UP = 3, MPC_Z_VEL_MAX_DN =
1.5 m/s. Yaw follows the commanded course when the commanded horizontal
speed exceeds 1 m/s and holds otherwise: r_c = MC_YAW_P (2.8) · wrap(ψ_sp − ψ)
limited to MPC_YAWRAUTO_MAX = 45°/s — a first-order heading response.
A ``Command.acceleration`` is added to a_c before the envelope, as PX4
OFFBOARD adds a trajectory set-point's acceleration to the velocity PID's
output (``_acc_sp`` is the feed-forward in ``_velocityControl``).

Closed-loop response (measured by tests/vehicles/test_multirotor.py, 2 m/s
step, small enough not to saturate): the velocity reaches 63 % after 0.62 s,
so the equivalent first-order time constant matches the τ_v ≈ 0.6 s
reference; but the 10→90 % rise time is 0.99 s, not the 2.2 τ_v = 1.32 s of
a true first-order lag (25 % shorter), with an 8 % overshoot. That is what
PX4's gains give: ignoring drag and lag, (1 + K_D) s² v = (K_P s + K_I) e,
whose zero at −K_I/K_P makes the rise fast and the tail slow (the ideal
linear loop with τ_att rises in 0.97 s; the test compares against it). We
kept the PX4 gains rather than detune them to fit a first-order number.
Vertically (K_P 4, K_I 2) the rise is 0.33 s with 13 % overshoot. Large
horizontal steps are acceleration-limited (5 m/s²).

Sources: PX4 Autopilot parameter reference and ``mc_pos_control``
(``PositionControl.cpp``, ``mc_pos_control_params.c``, v1.12–1.14 defaults);
Iris mass 1.5 kg from the PX4 SITL ``iris`` model; T/W ≈ 1.9 and τ_att ≈ 0.1 s
from docs/design (shared vehicle-models notes).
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

FloatArray = _checks.FloatArray

G = 9.80665
"""Standard gravity [m/s²]."""

_TWO_PI = 2.0 * math.pi

SOURCE = (
    "PX4 mc_pos_control defaults (MPC_XY_VEL_*_ACC 1.8/0.4/0.2, MPC_Z_VEL_*_ACC 4/2/0, "
    "MPC_ACC_HOR_MAX 5, MPC_TILTMAX_AIR 45, MPC_XY_VEL_MAX 12, MPC_Z_VEL_MAX_UP/DN 3/1.5); "
    "Iris 1.5 kg (PX4 SITL); drag c_D = 0.03 kg/m is flexfollow's choice"
)


@dataclass(frozen=True)
class MultirotorParams:
    """Physical parameters of a point-mass multirotor (defaults: 3DR Iris).

    Attributes:
        mass: m [kg] (Iris, PX4 SITL: 1.5).
        drag_coefficient: c_D [kg/m] in F_drag = −c_D |v_rel| v_rel (our choice, 0.03).
        tau_att: attitude / thrust-vector lag τ_att [s] (≈ 0.1).
        tilt_max_deg: maximum tilt [deg] (MPC_TILTMAX_AIR, 45).
        acc_hor_max: horizontal acceleration limit [m/s²] (MPC_ACC_HOR_MAX, 5).
        thrust_to_weight: maximum thrust / weight (Iris ≈ 1.9).
        thrust_min: minimum thrust as a fraction of the maximum (MPC_THR_MIN, 0.12).
        tau_yaw: yaw-rate lag [s] (0.1, our choice).
        yaw_rate_max_deg: yaw-rate limit [deg/s] (MC_YAWRATE_MAX, 200).
        tow_point: (3,) body point [m] where ``Environment.force`` acts; a point
            mass has no moments, so only the force matters.
    """

    mass: float = 1.5
    drag_coefficient: float = 0.03
    tau_att: float = 0.1
    tilt_max_deg: float = 45.0
    acc_hor_max: float = 5.0
    thrust_to_weight: float = 1.9
    thrust_min: float = 0.12
    tau_yaw: float = 0.1
    yaw_rate_max_deg: float = 200.0
    tow_point: FloatArray = field(default_factory=lambda: np.zeros(3))

    # Derived constants, filled in by __post_init__.
    a_xy_max: float = field(init=False, repr=False, compare=False, default=0.0)
    """Horizontal acceleration limit min(g tan θ_max, acc_hor_max) [m/s²]."""
    a_up_max: float = field(init=False, repr=False, compare=False, default=0.0)
    """Largest upward acceleration (T/W − 1) g [m/s²]."""
    a_down_max: float = field(init=False, repr=False, compare=False, default=0.0)
    """Largest downward acceleration (1 − thr_min T/W) g [m/s²]."""
    yaw_rate_max: float = field(init=False, repr=False, compare=False, default=0.0)
    """Yaw-rate limit [rad/s]."""

    def __post_init__(self) -> None:
        name = type(self).__name__
        s = object.__setattr__
        s(self, "mass", _checks.at_least(f"{name}.mass", self.mass, 0.0, strict=True))
        s(
            self,
            "drag_coefficient",
            _checks.at_least(f"{name}.drag_coefficient", self.drag_coefficient, 0.0),
        )
        s(self, "tau_att", _checks.at_least(f"{name}.tau_att", self.tau_att, 0.0, strict=True))
        tilt = _checks.finite(f"{name}.tilt_max_deg", self.tilt_max_deg)
        if not 0.0 < tilt < 90.0:
            raise ValueError(f"{name}.tilt_max_deg must lie in (0, 90), got {self.tilt_max_deg!r}")
        s(self, "tilt_max_deg", tilt)
        s(
            self,
            "acc_hor_max",
            _checks.at_least(f"{name}.acc_hor_max", self.acc_hor_max, 0.0, strict=True),
        )
        s(
            self,
            "thrust_to_weight",
            _checks.at_least(f"{name}.thrust_to_weight", self.thrust_to_weight, 1.0, strict=True),
        )
        thr_min = _checks.between(f"{name}.thrust_min", self.thrust_min, 0.0, 1.0)
        if thr_min * self.thrust_to_weight >= 1.0:
            raise ValueError(
                f"{name}.thrust_min must be below 1/thrust_to_weight "
                f"({1.0 / self.thrust_to_weight:g}) so the vehicle can descend, got {thr_min!r}"
            )
        s(self, "thrust_min", thr_min)
        s(self, "tau_yaw", _checks.at_least(f"{name}.tau_yaw", self.tau_yaw, 0.0, strict=True))
        s(
            self,
            "yaw_rate_max_deg",
            _checks.at_least(f"{name}.yaw_rate_max_deg", self.yaw_rate_max_deg, 0.0, strict=True),
        )
        s(self, "tow_point", _checks.vector(f"{name}.tow_point", self.tow_point))
        s(self, "a_xy_max", min(G * math.tan(math.radians(tilt)), self.acc_hor_max))
        s(self, "a_up_max", (self.thrust_to_weight - 1.0) * G)
        s(self, "a_down_max", (1.0 - thr_min * self.thrust_to_weight) * G)
        s(self, "yaw_rate_max", math.radians(self.yaw_rate_max_deg))


IRIS = MultirotorParams()
"""3DR Iris quadrotor (PX4 SITL mass, PX4 default limits)."""


def multirotor_derivative(
    t: float, x: FloatArray, u: FloatArray, env: Environment, p: MultirotorParams
) -> FloatArray:
    """ẋ = f(t, x, u, env) of the point-mass multirotor (see the module docstring).

    ``x`` = (n, e, d, v_n, v_e, v_d, a_n, a_e, a_d, ψ, r); ``u`` = (a_n, a_e, a_d
    commanded [m/s²], r commanded [rad/s]), saturated here.
    """
    return np.array(multirotor_derivative_values(t, x.tolist(), u.tolist(), env, p))


def multirotor_derivative_values(
    t: float, x: Sequence[float], u: Sequence[float], env: Environment, p: MultirotorParams
) -> tuple[float, ...]:
    """ẋ of :func:`multirotor_derivative` on plain floats: ``x`` and ``u`` as sequences
    of floats, ẋ as a tuple (:func:`multirotor_derivative` is this as an array)."""
    _n, _e, _d, vn, ve, vd, an, ae, ad, _psi, r = x
    cn, ce, cd, rc = u
    # Actuator envelope (saturation inside f).
    h = math.hypot(cn, ce)
    amax = p.a_xy_max
    if h > amax:
        k = amax / h
        cn *= k
        ce *= k
    if cd < -p.a_up_max:
        cd = -p.a_up_max
    elif cd > p.a_down_max:
        cd = p.a_down_max
    rmax = p.yaw_rate_max
    if rc > rmax:
        rc = rmax
    elif rc < -rmax:
        rc = -rmax
    wn, we, wd = env.wind.tolist()
    fn, fe, fd = env.force.tolist()
    rn = vn - wn
    re = ve - we
    rd = vd - wd
    inv_m = 1.0 / p.mass
    k = p.drag_coefficient * inv_m * math.sqrt(rn * rn + re * re + rd * rd)
    inv_tau = 1.0 / p.tau_att
    return (
        vn,
        ve,
        vd,
        an - k * rn + fn * inv_m,
        ae - k * re + fe * inv_m,
        ad - k * rd + fd * inv_m,
        (cn - an) * inv_tau,
        (ce - ae) * inv_tau,
        (cd - ad) * inv_tau,
        r,
        (rc - r) / p.tau_yaw,
    )


class MultirotorModel:
    """:class:`~flexfollow.vehicles.base.VehicleModel` of a point-mass multirotor."""

    state_names: tuple[str, ...] = (
        "n [m]",
        "e [m]",
        "d [m]",
        "v_n [m/s]",
        "v_e [m/s]",
        "v_d [m/s]",
        "a_n [m/s²]",
        "a_e [m/s²]",
        "a_d [m/s²]",
        "psi [rad]",
        "r [rad/s]",
    )
    input_names: tuple[str, ...] = (
        "a_n_cmd [m/s²]",
        "a_e_cmd [m/s²]",
        "a_d_cmd [m/s²]",
        "r_cmd [rad/s]",
    )

    def __init__(self, params: MultirotorParams = IRIS, name: str = "multirotor") -> None:
        if not isinstance(params, MultirotorParams):
            raise TypeError(f"params must be MultirotorParams, got {type(params).__name__}")
        self.params = params
        self.name = name
        self.tow_point: FloatArray = params.tow_point

    def derivative(self, t: float, x: FloatArray, u: FloatArray, env: Environment) -> FloatArray:
        return multirotor_derivative(t, x, u, env, self.params)

    def derivative_values(
        self, t: float, x: Sequence[float], u: Sequence[float], env: Environment
    ) -> tuple[float, ...]:
        """ẋ on floats (:class:`~flexfollow.vehicles.base.FloatDerivative`):
        :func:`multirotor_derivative_values`."""
        return multirotor_derivative_values(t, x, u, env, self.params)

    def native_kernel(self) -> NativeKernel:
        """The compiled RK4 step (:class:`~flexfollow.vehicles.base.NativeStep`)."""
        p = self.params
        k = (p.a_xy_max, p.a_up_max, p.a_down_max, p.yaw_rate_max, p.mass,
             p.drag_coefficient, p.tau_att, p.tau_yaw)  # fmt: skip
        return NativeKernel("multirotor_rk4", np.array(k), len(self.state_names))

    def observe(self, x: FloatArray, env: Environment) -> VehicleState:
        v = x.tolist()
        return VehicleState.unchecked(
            position=np.array(v[0:3]),
            velocity=np.array(v[3:6]),
            heading=v[9] % _TWO_PI,
            yaw_rate=v[10],
        )

    def initial_state(
        self, position: FloatArray, heading: float = 0.0, speed: float = 0.0
    ) -> FloatArray:
        """Level flight at ``speed`` along ``heading`` in calm air; the produced
        acceleration is trimmed to cancel drag (clipped to the envelope)."""
        pn, pe, pd = _checks.vector3("position", position)
        psi = _checks.finite("heading", heading)
        spd = _checks.at_least("speed", speed, 0.0)
        p = self.params
        vn, ve = spd * math.cos(psi), spd * math.sin(psi)
        a_trim = min(p.drag_coefficient / p.mass * spd * spd, p.a_xy_max)
        return np.array(
            [
                pn,
                pe,
                pd,
                vn,
                ve,
                0.0,
                a_trim * math.cos(psi),
                a_trim * math.sin(psi),
                0.0,
                psi,
                0.0,
            ]
        )


@dataclass(frozen=True)
class MultirotorGains:
    """PX4 velocity-loop gains and set-point limits (PX4 defaults).

    Attributes:
        kp_xy, ki_xy, kd_xy: MPC_XY_VEL_P_ACC / _I_ACC / _D_ACC (1.8, 0.4, 0.2).
        kp_z, ki_z, kd_z: MPC_Z_VEL_P_ACC / _I_ACC / _D_ACC (4.0, 2.0, 0.0).
        max_xy_speed: MPC_XY_VEL_MAX [m/s] (12).
        max_up_speed: MPC_Z_VEL_MAX_UP [m/s] (3).
        max_down_speed: MPC_Z_VEL_MAX_DN [m/s] (1.5).
        veld_lp_hz: cut-off of the velocity-derivative filter [Hz] (MPC_VELD_LP, 5).
        yaw_p: heading gain [1/s] (MC_YAW_P, 2.8).
        yaw_rate_max_deg: yaw-rate set-point limit [deg/s] (MPC_YAWRAUTO_MAX, 45).
        yaw_follow_speed: commanded horizontal speed [m/s] above which the heading
            follows the course; below it the heading is held (1.0, our choice).
    """

    kp_xy: float = 1.8
    ki_xy: float = 0.4
    kd_xy: float = 0.2
    kp_z: float = 4.0
    ki_z: float = 2.0
    kd_z: float = 0.0
    max_xy_speed: float = 12.0
    max_up_speed: float = 3.0
    max_down_speed: float = 1.5
    veld_lp_hz: float = 5.0
    yaw_p: float = 2.8
    yaw_rate_max_deg: float = 45.0
    yaw_follow_speed: float = 1.0

    def __post_init__(self) -> None:
        name = type(self).__name__
        for f in ("kp_xy", "kp_z", "max_xy_speed", "max_up_speed", "max_down_speed"):
            object.__setattr__(
                self, f, _checks.at_least(f"{name}.{f}", getattr(self, f), 0.0, strict=True)
            )
        for f in ("ki_xy", "kd_xy", "ki_z", "kd_z", "yaw_p", "yaw_follow_speed"):
            object.__setattr__(self, f, _checks.at_least(f"{name}.{f}", getattr(self, f), 0.0))
        for f in ("veld_lp_hz", "yaw_rate_max_deg"):
            object.__setattr__(
                self, f, _checks.at_least(f"{name}.{f}", getattr(self, f), 0.0, strict=True)
            )


PX4_GAINS = MultirotorGains()
"""PX4 default velocity-loop gains and limits."""


class MultirotorVelocityAutopilot:
    """PX4-like velocity controller: Command.velocity → commanded acceleration.

    Output ``u`` = (a_n, a_e, a_d [m/s²], r [rad/s]), already inside the
    model's envelope (PX4 limits its set-point the same way). See the module
    docstring for the control law and its sources.
    """

    def __init__(self, params: MultirotorParams = IRIS, gains: MultirotorGains = PX4_GAINS) -> None:
        self.params = params
        self.gains = gains
        self._int = [0.0, 0.0, 0.0]
        self._v_prev: list[float] | None = None
        self._vdot = [0.0, 0.0, 0.0]
        self._psi_sp: float | None = None
        self._tau_d = 1.0 / (2.0 * math.pi * gains.veld_lp_hz)
        self._arw = 2.0 / gains.kp_xy
        self._r_max = math.radians(gains.yaw_rate_max_deg)

    def command(self, t: float, dt: float, state: VehicleState, setpoint: Command) -> FloatArray:
        g = self.gains
        p = self.params
        sn, se, sd = setpoint.velocity.tolist()
        # Set-point limits (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP / _DN).
        h = math.hypot(sn, se)
        if h > g.max_xy_speed:
            k = g.max_xy_speed / h
            sn *= k
            se *= k
        if sd < -g.max_up_speed:
            sd = -g.max_up_speed
        elif sd > g.max_down_speed:
            sd = g.max_down_speed
        vn, ve, vd = state.velocity.tolist()
        vdot = self._vdot
        prev = self._v_prev
        if prev is not None and dt > 0.0:
            alpha = dt / (self._tau_d + dt)
            vdot[0] += alpha * ((vn - prev[0]) / dt - vdot[0])
            vdot[1] += alpha * ((ve - prev[1]) / dt - vdot[1])
            vdot[2] += alpha * ((vd - prev[2]) / dt - vdot[2])
        self._v_prev = [vn, ve, vd]
        en, ee, ed = sn - vn, se - ve, sd - vd
        integ = self._int
        an = g.kp_xy * en + integ[0] - g.kd_xy * vdot[0]
        ae = g.kp_xy * ee + integ[1] - g.kd_xy * vdot[1]
        ad = g.kp_z * ed + integ[2] - g.kd_z * vdot[2]
        acc = setpoint.acceleration
        if acc is not None:
            # PX4 OFFBOARD (PositionControl::_velocityControl): a trajectory set-point's
            # acceleration is the feed-forward the velocity PID's output is added to.
            fn, fe, fd = acc.tolist()
            if math.isfinite(fn) and math.isfinite(fe) and math.isfinite(fd):
                an, ae, ad = an + fn, ae + fe, ad + fd
        # Envelope.
        h = math.hypot(an, ae)
        amax = p.a_xy_max
        san, sae = an, ae
        if h > amax:
            k = amax / h
            san *= k
            sae *= k
        sad = min(max(ad, -p.a_up_max), p.a_down_max)
        # Anti-windup: PX4 tracking horizontally, conditional vertically.
        integ[0] += g.ki_xy * (en - self._arw * (an - san)) * dt
        integ[1] += g.ki_xy * (ee - self._arw * (ae - sae)) * dt
        if not ((ad > sad and ed > 0.0) or (ad < sad and ed < 0.0)):
            integ[2] += g.ki_z * ed * dt
        # Heading: follow the course when moving, hold otherwise.
        psi = state.heading
        if self._psi_sp is None:
            self._psi_sp = psi
        if setpoint.speed > g.yaw_follow_speed:
            self._psi_sp = setpoint.course
        rc = g.yaw_p * wrap_pi(self._psi_sp - psi)
        rc = min(max(rc, -self._r_max), self._r_max)
        return np.array([san, sae, sad, rc])


def multirotor(
    command_delay: float = 0.0,
    params: MultirotorParams = IRIS,
    gains: MultirotorGains = PX4_GAINS,
) -> Vehicle:
    """An Iris-like multirotor with the PX4 velocity loop (3-D, max 12 m/s)."""
    model = MultirotorModel(params)
    return Vehicle(
        model=model,
        make_autopilot=lambda: MultirotorVelocityAutopilot(params, gains),
        command_delay=command_delay,
        planar=False,
        max_speed=gains.max_xy_speed,
        min_speed=0.0,
        source=SOURCE,
        time_constant=MULTIROTOR_TIME_CONSTANT,
        accepts_acceleration=True,
    )


MULTIROTOR_TIME_CONSTANT = 0.65
"""τ [s] of the PX4-like velocity loop: 63 % of a 5 → 7.5 m/s speed step and of a
30° turn of the velocity vector at 5 m/s (tests/vehicles/test_response.py); the
equivalent first-order response of PX4's defaults is τ_v ≈ 0.6 s (docs/vehicle-models.md)."""
