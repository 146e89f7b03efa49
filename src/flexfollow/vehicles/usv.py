"""USV 3-DOF maneuvering model, its actuators and a speed + course autopilot.

Model (Fossen 2021, *Handbook of Marine Craft Hydrodynamics and Motion
Control*, 2nd ed., Wiley: Ch. 2 for the planar kinematics, Ch. 6-7 for the
3-DOF maneuvering model, Ch. 8 for the relative-velocity current model;
Skjetne, Smogeli & Fossen 2004, *Modeling, Identification and Control*
25(1):3-27, Sec. 2 for the same structure with the nonlinear damping matrix)::

    η̇ = R(ψ) ν_r + v_c                                   (kinematics, NED)
    M ν̇_r + C(ν_r) ν_r + D(ν_r) ν_r = τ + τ_ext           (kinetics, body)

with η = (north, east, ψ), ν_r = (u_r, v_r, r) the velocity relative to the
water, v_c the NED current and::

    M = [[m11, 0, 0], [0, m22, m23], [0, m32, m33]]
    C(ν) = [[0, 0, −(m22 v + m23 r)], [0, 0, m11 u], [m22 v + m23 r, −m11 u, 0]]
    D(ν) = [[d11, 0, 0], [0, d22, d23], [0, d32, d33]]
    d11 = −X_u − X_|u|u |u| − X_uuu u²
    d22 = −Y_v − Y_|v|v |v| − Y_|r|v |r|,   d23 = −Y_r − Y_|v|r |v| − Y_|r|r |r|
    d32 = −N_v − N_|v|v |v| − N_|r|v |r|,   d33 = −N_r − N_|v|r |v| − N_|r|r |r|

plus, optionally, a cross-flow drag term (Fossen 2021, Ch. 6, cross-flow drag
principle) integrated *exactly* over the hull length instead of Fossen's
20-strip sum::

    Y_cf = −c ∫ |v + x r| (v + x r) dx,   N_cf = −c ∫ x |v + x r| (v + x r) dx,
    x ∈ [−L/2, L/2],   c = ½ ρ T C_d  (Hoerner's 2-D coefficient)

**Current.** The current is assumed constant in NED and irrotational. Then
the kinetics can be written in the relative velocity alone and the current
enters only the kinematics (Fossen 2021, Ch. 8 and Ch. 10, the
relative-velocity property of C_RB); we apply the page's C(ν) to the full
relative velocity, the usual approximation. A slowly varying current is
accepted but its time derivative is neglected: the relative velocity is
continuous, so the velocity over ground follows a change of current at once.

**External force.** ``env.force`` is an NED force [N] at the body point
``tow_point`` (x_t, y_t): rotated into the body frame it adds X = F_x,
Y = F_y and N = x_t F_y − y_t F_x.

**Actuators** are states inside x: first-order lags with rate limits,
``ẋ_a = clip((sat(u_cmd) − x_a) / T, ±rate)``; the command is saturated
inside f. Two kinds:

* twin fixed propellers (Otter): x_a = shaft speeds n [rad/s], thrust
  ``k n|n|`` (k ahead / astern), τ_u = T_port + T_stbd,
  τ_r = l (T_port − T_stbd). The port propeller sits at y = −l (NED body
  frame, y to starboard), so more port thrust turns the bow to starboard
  (positive r).
* generalized force (CyberShip II, Telemetron stand-in): x_a = (τ_u [N],
  τ_r [N m]).

**Passivity.** C(ν) is skew-symmetric, so with D(ν) positive semi-definite
the kinetic energy ½ν_rᵀMν_r cannot grow without input. This holds for the
Otter and Telemetron sets. It does *not* hold for the published
CyberShip II damping: its linear sway-yaw block [[0.890, 7.25], [−0.031, 1.90]]
is not positive definite, so a coasting hull with combined sway and yaw can
gain kinetic energy briefly (pure surge coasting is dissipative).

State vector x = [north [m], east [m], ψ [rad], u_r [m/s], v_r [m/s],
r [rad/s], actuator 1, actuator 2]; z is not modelled (observe reports 0).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from flexfollow import _checks, compiled
from flexfollow.angles import wrap_pi
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.base import Environment, NativeKernel, Vehicle
from flexfollow.vehicles.reference import HeadingReference

FloatArray = _checks.FloatArray

_TAU = 2.0 * math.pi
_PI = math.pi
_G = 9.81
"""Acceleration of gravity [m/s²] (the value otter.py uses)."""

__all__ = [
    "Actuation",
    "USVAutopilot",
    "USVAutopilotGains",
    "USVModel",
    "USVParams",
    "cybership2",
    "cybership2_params",
    "otter",
    "otter_params",
    "steady_speed",
    "surge_trim_force",
    "telemetron",
    "telemetron_params",
    "usv_derivative",
]


_wrap_pi = wrap_pi
"""Angles wrapped to (−π, π] (:func:`flexfollow.angles.wrap_pi`, the one primitive)."""


class Actuation(StrEnum):
    """How the model's two inputs act on the hull."""

    TWIN_PROPELLER = "twin_propeller"
    """Two fixed propellers at y = ±prop_arm; inputs are shaft speeds [rad/s]."""
    FORCE = "force"
    """Generalized surge force [N] and yaw moment [N m]."""


def _pair(where: str, value: object) -> tuple[float, float]:
    try:
        items = list(value)  # type: ignore[call-overload]
    except TypeError:
        raise ValueError(f"{where} must be two numbers, got {value!r}") from None
    if len(items) != 2:
        raise ValueError(f"{where} must be two numbers, got {value!r}")
    return _checks.finite(f"{where}[0]", items[0]), _checks.finite(f"{where}[1]", items[1])


@dataclass(frozen=True)
class USVParams:
    """One USV parameter set for :func:`usv_derivative` (SI units, SNAME notation).

    Hydrodynamic derivatives follow the sign convention of Fossen (2021):
    damping derivatives are normally negative (X_u < 0 means drag). The
    names drop the bars: ``X_uu`` is X_|u|u, ``Y_rv`` is Y_|r|v and so on.

    Attributes:
        name: short label.
        m11: surge inertia m − X_u̇ [kg].
        m22: sway inertia m − Y_v̇ [kg].
        m23: sway-yaw inertia m x_g − Y_ṙ [kg m].
        m32: yaw-sway inertia m x_g − N_v̇ [kg m].
        m33: yaw inertia I_z − N_ṙ [kg m²].
        X_u: linear surge damping [kg/s]; X_uu: X_|u|u [kg/m]; X_uuu [kg s/m²].
        Y_v [kg/s], Y_vv: Y_|v|v [kg/m], Y_rv: Y_|r|v [kg], Y_r [kg m/s],
            Y_vr: Y_|v|r [kg], Y_rr: Y_|r|r [kg m]: sway damping.
        N_v [kg m/s], N_vv: N_|v|v [kg], N_rv: N_|r|v [kg m], N_r [kg m²/s],
            N_vr: N_|v|r [kg m], N_rr: N_|r|r [kg m²]: yaw damping.
        cross_flow: c = ½ ρ T C_d [kg/m³ · m] of the cross-flow drag strip
            integral (0 disables it).
        length: hull length L [m] (cross-flow integral, default tow point).
        actuation: :class:`Actuation` kind.
        input_min, input_max: saturation of the two commands (rad/s for
            propellers; N and N m for forces). Zero must lie inside.
        actuator_time_constant: first-order lag T of each actuator [s].
        actuator_rate_limit: max rate of each actuator state [unit/s].
        prop_arm: lateral distance l of each propeller from the centre line [m]
            (twin propellers only).
        k_ahead, k_astern: thrust coefficients k in T = k n|n| [N s²/rad²]
            for n > 0 and n < 0 (twin propellers only).
        tow_point: body-frame point (x, y, z) [m] where ``Environment.force``
            acts; z is ignored (planar model).
    """

    name: str
    m11: float
    m22: float
    m23: float
    m32: float
    m33: float
    actuation: Actuation
    input_min: tuple[float, float]
    input_max: tuple[float, float]
    actuator_time_constant: tuple[float, float]
    actuator_rate_limit: tuple[float, float]
    length: float
    tow_point: tuple[float, float, float]
    X_u: float = 0.0
    X_uu: float = 0.0
    X_uuu: float = 0.0
    Y_v: float = 0.0
    Y_vv: float = 0.0
    Y_rv: float = 0.0
    Y_r: float = 0.0
    Y_vr: float = 0.0
    Y_rr: float = 0.0
    N_v: float = 0.0
    N_vv: float = 0.0
    N_rv: float = 0.0
    N_r: float = 0.0
    N_vr: float = 0.0
    N_rr: float = 0.0
    cross_flow: float = 0.0
    prop_arm: float = 0.0
    k_ahead: float = 0.0
    k_astern: float = 0.0
    _k: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        def put(name: str, value: object) -> None:
            object.__setattr__(self, name, value)

        w = "USVParams."
        put("actuation", _checks.choice(w + "actuation", self.actuation, Actuation))
        for name in ("m11", "m22", "m33", "length"):
            put(name, _checks.at_least(w + name, getattr(self, name), 0.0, strict=True))
        for name in ("m23", "m32", "Y_rv", "Y_r", "Y_vr", "Y_rr", "N_v", "N_vv", "N_rv", "N_vr"):
            put(name, _checks.finite(w + name, getattr(self, name)))
        for name in ("X_u", "X_uu", "X_uuu", "Y_v", "Y_vv", "N_r", "N_rr"):
            value = _checks.finite(w + name, getattr(self, name))
            if value > 0.0:
                raise ValueError(f"{w}{name} must be ≤ 0 (a damping derivative), got {value!r}")
            put(name, value)
        det = self.m22 * self.m33 - self.m23 * self.m32
        if det <= 0.0:
            raise ValueError(
                f"{w}m23/m32 make the inertia matrix singular: m22 m33 − m23 m32 = {det!r}"
            )
        put("cross_flow", _checks.at_least(w + "cross_flow", self.cross_flow, 0.0))
        lo = _pair(w + "input_min", self.input_min)
        hi = _pair(w + "input_max", self.input_max)
        for i in range(2):
            if not lo[i] <= 0.0 <= hi[i] or lo[i] == hi[i]:
                raise ValueError(
                    f"{w}input_min[{i}]/input_max[{i}] must satisfy min ≤ 0 ≤ max, min < max;"
                    f" got {lo[i]!r}, {hi[i]!r}"
                )
        put("input_min", lo)
        put("input_max", hi)
        tc = _pair(w + "actuator_time_constant", self.actuator_time_constant)
        rate = _pair(w + "actuator_rate_limit", self.actuator_rate_limit)
        for i in range(2):
            _checks.at_least(f"{w}actuator_time_constant[{i}]", tc[i], 0.0, strict=True)
            _checks.at_least(f"{w}actuator_rate_limit[{i}]", rate[i], 0.0, strict=True)
        put("actuator_time_constant", tc)
        put("actuator_rate_limit", rate)
        twin = self.actuation is Actuation.TWIN_PROPELLER
        for name in ("prop_arm", "k_ahead", "k_astern"):
            put(name, _checks.at_least(w + name, getattr(self, name), 0.0, strict=twin))
        put("tow_point", _checks.vector3(w + "tow_point", self.tow_point))
        put(
            "_k",
            (
                self.m11,
                self.m22,
                self.m23,
                self.m32,
                self.m33,
                1.0 / det,
                self.X_u,
                self.X_uu,
                self.X_uuu,
                self.Y_v,
                self.Y_vv,
                self.Y_rv,
                self.Y_r,
                self.Y_vr,
                self.Y_rr,
                self.N_v,
                self.N_vv,
                self.N_rv,
                self.N_r,
                self.N_vr,
                self.N_rr,
                self.cross_flow,
                0.5 * self.length,
                1.0 if twin else 0.0,
                lo[0],
                hi[0],
                lo[1],
                hi[1],
                1.0 / tc[0],
                1.0 / tc[1],
                rate[0],
                rate[1],
                self.prop_arm,
                self.k_ahead,
                self.k_astern,
                self.tow_point[0],
                self.tow_point[1],
            ),
        )

    @property
    def thrust_range(self) -> tuple[float, float]:
        """(min, max) thrust of one propeller [N] (twin propellers only)."""
        n_lo, n_hi = self.input_min[0], self.input_max[0]
        return -self.k_astern * n_lo * n_lo, self.k_ahead * n_hi * n_hi

    @property
    def surge_force_range(self) -> tuple[float, float]:
        """(min, max) surge force τ_u [N] the actuators can produce."""
        if self.actuation is Actuation.TWIN_PROPELLER:
            t_lo, t_hi = self.thrust_range
            return 2.0 * t_lo, 2.0 * t_hi
        return self.input_min[0], self.input_max[0]

    @property
    def yaw_moment_max(self) -> float:
        """Largest |τ_r| [N m] the actuators can produce (twin propellers: full
        differential thrust, which leaves a surge force of T_max + T_min)."""
        if self.actuation is Actuation.TWIN_PROPELLER:
            t_lo, t_hi = self.thrust_range
            return self.prop_arm * (t_hi - t_lo)
        return min(-self.input_min[1], self.input_max[1])


def usv_derivative(
    t: float, x: FloatArray, u: FloatArray, env: Environment, p: USVParams
) -> FloatArray:
    """ẋ = f(t, x, u, env) of the 3-DOF USV model (see the module docstring).

    Args:
        t: time [s] (unused: the model is time-invariant).
        x: (8,) state [north, east, ψ, u_r, v_r, r, actuator 1, actuator 2].
        u: (2,) actuator commands (saturated here to ``p.input_min/max``).
        env: current (NED, [m/s]) and external force (NED, [N], at the tow point).
        p: parameter set.

    Returns:
        (8,) time derivative. Pure: the arguments are not modified.
    """
    return np.array(usv_derivative_values(t, x.tolist(), u.tolist(), env, p))


def usv_derivative_values(
    t: float, x: Sequence[float], u: Sequence[float], env: Environment, p: USVParams
) -> tuple[float, ...]:
    """ẋ of :func:`usv_derivative` on plain floats: ``x`` and ``u`` as sequences
    of floats, ẋ as a tuple (:func:`usv_derivative` is this as an array)."""
    (
        m11,
        m22,
        m23,
        m32,
        m33,
        inv_det,
        Xu,
        Xuu,
        Xuuu,
        Yv,
        Yvv,
        Yrv,
        Yr,
        Yvr,
        Yrr,
        Nv,
        Nvv,
        Nrv,
        Nr,
        Nvr,
        Nrr,
        ccf,
        h,
        twin,
        lo1,
        hi1,
        lo2,
        hi2,
        iT1,
        iT2,
        rate1,
        rate2,
        arm,
        k_a,
        k_s,
        xt,
        yt,
    ) = p._k
    _, _, psi, ur, vr, r, a1, a2 = x
    c1, c2 = u
    cn, ce, _ = env.current.tolist()
    fn, fe, _ = env.force.tolist()

    # Actuators: saturated command, first-order lag with rate limit.
    c1 = lo1 if c1 < lo1 else (hi1 if c1 > hi1 else c1)
    c2 = lo2 if c2 < lo2 else (hi2 if c2 > hi2 else c2)
    d1 = (c1 - a1) * iT1
    d1 = -rate1 if d1 < -rate1 else (rate1 if d1 > rate1 else d1)
    d2 = (c2 - a2) * iT2
    d2 = -rate2 if d2 < -rate2 else (rate2 if d2 > rate2 else d2)
    a1 = lo1 if a1 < lo1 else (hi1 if a1 > hi1 else a1)
    a2 = lo2 if a2 < lo2 else (hi2 if a2 > hi2 else a2)
    if twin:
        t1 = (k_a if a1 > 0.0 else k_s) * a1 * abs(a1)
        t2 = (k_a if a2 > 0.0 else k_s) * a2 * abs(a2)
        tau_u = t1 + t2
        tau_r = arm * (t1 - t2)
    else:
        tau_u = a1
        tau_r = a2

    cpsi = math.cos(psi)
    spsi = math.sin(psi)
    # External NED force at the tow point, in body axes.
    fx = cpsi * fn + spsi * fe
    fy = cpsi * fe - spsi * fn

    au = abs(ur)
    av = abs(vr)
    ar = abs(r)
    d11 = -Xu - Xuu * au - Xuuu * ur * ur
    d22 = -Yv - Yvv * av - Yrv * ar
    d23 = -Yr - Yvr * av - Yrr * ar
    d32 = -Nv - Nvv * av - Nrv * ar
    d33 = -Nr - Nvr * av - Nrr * ar
    mvr = m22 * vr + m23 * r

    X = tau_u + fx + mvr * r - d11 * ur
    Y = fy - m11 * ur * r - d22 * vr - d23 * r
    N = tau_r + xt * fy - yt * fx - mvr * ur + m11 * ur * vr - d32 * vr - d33 * r

    if ccf > 0.0:
        # Exact strip integral of |w| w, w(x) = v + x r, over x ∈ [−h, h].
        w1 = vr - h * r
        w2 = vr + h * r
        if w1 * w2 >= 0.0:  # no sign change along the hull: polynomial integrals
            s = ccf if vr > 0.0 else -ccf
            L = 2.0 * h
            Y -= s * (vr * vr * L + r * r * L * L * L / 12.0)
            N -= s * (vr * r * L * L * L / 6.0)
        else:  # sign change inside the hull, so r ≠ 0
            q1 = abs(w1) ** 3
            q2 = abs(w2) ** 3
            Y -= ccf * (q2 - q1) / (3.0 * r)
            f1 = 0.25 * w1 * q1 - vr * q1 / 3.0
            f2 = 0.25 * w2 * q2 - vr * q2 / 3.0
            N -= ccf * (f2 - f1) / (r * r)

    return (
        cpsi * ur - spsi * vr + cn,
        spsi * ur + cpsi * vr + ce,
        r,
        X / m11,
        (m33 * Y - m23 * N) * inv_det,
        (m22 * N - m32 * Y) * inv_det,
        d1,
        d2,
    )


def surge_trim_force(p: USVParams, speed: float) -> float:
    """Surge force [N] that holds a straight-line ``speed`` [m/s] through the water."""
    u = float(speed)
    return (-p.X_u - p.X_uu * abs(u) - p.X_uuu * u * u) * u


def steady_speed(p: USVParams, tau_u: float) -> float:
    """Straight-line steady speed [m/s] through the water under surge force ``tau_u`` [N].

    Inverts :func:`surge_trim_force` (monotone because the surge damping
    derivatives are ≤ 0) by bisection.
    """
    tau = _checks.finite("tau_u", tau_u)
    if tau == 0.0:
        return 0.0
    sign = 1.0 if tau > 0.0 else -1.0
    lo, hi = 0.0, 1.0
    while surge_trim_force(p, sign * hi) * sign < abs(tau):
        hi *= 2.0
        if hi > 1e6:
            raise ValueError(f"USVParams.X_u etc.: no surge damping to balance tau_u={tau!r}")
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if surge_trim_force(p, sign * mid) * sign < abs(tau):
            lo = mid
        else:
            hi = mid
    return sign * 0.5 * (lo + hi)


def _trim_actuators(p: USVParams, tau_u: float) -> tuple[float, float]:
    """Actuator states producing surge force ``tau_u`` and no yaw moment."""
    if p.actuation is Actuation.TWIN_PROPELLER:
        t_lo, t_hi = p.thrust_range
        thrust = min(max(0.5 * tau_u, t_lo), t_hi)
        n = math.sqrt(thrust / p.k_ahead) if thrust >= 0.0 else -math.sqrt(-thrust / p.k_astern)
        return n, n
    return min(max(tau_u, p.input_min[0]), p.input_max[0]), 0.0


class USVModel:
    """:class:`~flexfollow.vehicles.base.VehicleModel` of a 3-DOF USV.

    Args:
        params: the parameter set.
        name: label (defaults to ``params.name``).
    """

    def __init__(self, params: USVParams, name: str | None = None) -> None:
        self.params = params
        self.name: str = params.name if name is None else str(name)
        if params.actuation is Actuation.TWIN_PROPELLER:
            act: tuple[str, str] = ("n_port [rad/s]", "n_stbd [rad/s]")
            self.input_names: tuple[str, ...] = ("n_port_cmd [rad/s]", "n_stbd_cmd [rad/s]")
        else:
            act = ("tau_u [N]", "tau_r [N m]")
            self.input_names = ("tau_u_cmd [N]", "tau_r_cmd [N m]")
        self.state_names: tuple[str, ...] = (
            "north [m]",
            "east [m]",
            "psi [rad]",
            "u_r [m/s]",
            "v_r [m/s]",
            "r [rad/s]",
            *act,
        )
        tow = np.array(params.tow_point, dtype=np.float64)
        tow.setflags(write=False)
        self.tow_point: FloatArray = tow

    def __repr__(self) -> str:
        return f"USVModel({self.name!r})"

    def derivative(self, t: float, x: FloatArray, u: FloatArray, env: Environment) -> FloatArray:
        """ẋ = f(t, x, u, env): delegates to :func:`usv_derivative`."""
        return usv_derivative(t, x, u, env, self.params)

    def derivative_values(
        self, t: float, x: Sequence[float], u: Sequence[float], env: Environment
    ) -> tuple[float, ...]:
        """ẋ on floats (:class:`~flexfollow.vehicles.base.FloatDerivative`):
        :func:`usv_derivative_values`."""
        return usv_derivative_values(t, x, u, env, self.params)

    def native_kernel(self) -> NativeKernel:
        """The compiled RK4 step (:class:`~flexfollow.vehicles.base.NativeStep`):
        ``usv_rk4`` on ``USVParams._k``."""
        return NativeKernel("usv_rk4", np.array(self.params._k), len(self.state_names))

    def observe(self, x: FloatArray, env: Environment) -> VehicleState:
        """True state: NED position (z = 0), velocity over ground R(ψ)ν_r + v_c
        (z = 0), heading wrapped to [0, 2π), yaw rate r."""
        n, e, psi, ur, vr, r = x.tolist()[:6]
        cn, ce, _ = env.current.tolist()
        c = math.cos(psi)
        s = math.sin(psi)
        return VehicleState.unchecked(
            position=np.array([n, e, 0.0]),
            velocity=np.array([c * ur - s * vr + cn, s * ur + c * vr + ce, 0.0]),
            heading=psi % _TAU,
            yaw_rate=r,
        )

    def initial_state(
        self, position: FloatArray, heading: float = 0.0, speed: float = 0.0
    ) -> FloatArray:
        """State at ``position`` [m] (z ignored), ``heading`` [rad], surge ``speed``
        [m/s] through the water, actuators trimmed for that straight-line speed
        (saturated if the speed is beyond the actuators)."""
        n, e, _ = _checks.vector3("initial_state.position", position)
        psi = _checks.finite("initial_state.heading", heading)
        u = _checks.finite("initial_state.speed", speed)
        a1, a2 = _trim_actuators(self.params, surge_trim_force(self.params, u))
        return np.array([n, e, psi, u, 0.0, 0.0, a1, a2])


@dataclass(frozen=True)
class USVAutopilotGains:
    """Tuning of :class:`USVAutopilot` (the gains follow from these and the model).

    Attributes:
        speed_bandwidth: ω_u [rad/s] of the speed PI (pole placement, ζ = 1).
        speed_time_constant: T_u [s] of the first-order speed reference filter.
        accel_max: acceleration limit of the speed reference [m/s²].
        heading_wn: ω_n [rad/s] of the heading PID (pole placement).
        heading_zeta: ζ [-] of the heading PID.
        ref_wn: ω_d [rad/s] of the third-order heading reference model.
        ref_zeta: ζ_d [-] of the reference model.
        yaw_rate_max: yaw-rate limit of the reference model [rad/s].
        yaw_accel_max: yaw-acceleration limit of the reference model [rad/s²].
        lateral_accel_max: limit on U_ref · r_ref [m/s²]: the reference turns
            no faster than this over the speed (directionally unstable hulls
            need a yaw moment that grows with speed and turn rate).
        crab_time_constant: low-pass time constant [s] of the crab-angle
            estimate (course − heading) that turns the heading loop into a
            course-over-ground loop.
        crab_max: limit on the crab-angle estimate [rad].
        course_speed: speed over ground [m/s] below which course is not
            meaningful: the crab estimate decays to 0 (pure heading control).
        stop_speed: set-points slower than this [m/s] mean "stop": the
            heading is held and the surge force fades to zero.
        integral_fraction: share of the actuator range each integrator may use.
    """

    speed_bandwidth: float
    speed_time_constant: float
    accel_max: float
    heading_wn: float
    heading_zeta: float
    ref_wn: float
    ref_zeta: float
    yaw_rate_max: float
    yaw_accel_max: float
    lateral_accel_max: float
    crab_time_constant: float
    crab_max: float
    course_speed: float
    stop_speed: float
    integral_fraction: float = 0.5

    def __post_init__(self) -> None:
        w = "USVAutopilotGains."
        for name in (
            "speed_bandwidth",
            "speed_time_constant",
            "accel_max",
            "heading_wn",
            "heading_zeta",
            "ref_wn",
            "ref_zeta",
            "yaw_rate_max",
            "yaw_accel_max",
            "lateral_accel_max",
            "crab_time_constant",
            "stop_speed",
        ):
            value = _checks.at_least(w + name, getattr(self, name), 0.0, strict=True)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "crab_max", _checks.between(w + "crab_max", self.crab_max, 0, 1.5))
        object.__setattr__(
            self, "course_speed", _checks.at_least(w + "course_speed", self.course_speed, 0.0)
        )
        object.__setattr__(
            self,
            "integral_fraction",
            _checks.between(w + "integral_fraction", self.integral_fraction, 0.0, 1.0),
        )


class USVAutopilot:
    """Speed-over-ground + course-over-ground autopilot for :class:`USVModel`.

    **Speed loop.** A first-order, acceleration-limited reference U_ref
    follows ``setpoint.speed`` (clipped to the top speed). The surge force is
    feed-forward from the model plus PI feedback on the speed over ground,
    measured as the ground velocity projected on the expected course ψ + β̂
    (β̂ below), which is the SOG in steady motion but keeps its sign::

        τ_u = m11 U̇_ref + d11(U_ref) U_ref − σ (K_p e + K_i ∫e),  e = U_g − U_ref
        K_p = 2 ω_u m11 − (−X_u),  K_i = ω_u² m11   (pole placement, ζ = 1)

    σ = min(1, U_ref / stop_speed) fades the feedback out near standstill,
    where the course (hence the projection) is meaningless and the hull,
    with zero surge force, drifts with the current.
    Anti-windup: conditional integration (frozen while the allocation
    saturates in the direction the error pushes) plus a clamp.

    **Course loop.** Heading PID with a third-order reference model, as the
    Otter heading autopilot in Fossen's PythonVehicleSimulator
    (``PIDpolePlacement``; Fossen 2021, Ch. 12 reference models and Ch. 15
    PID pole placement), with model feed-forward added::

        τ_r = m a_d + d(r_d) r_d − K_p e_ψ − K_d e_r − K_i ∫e_ψ
        K_p = m ω_n²,  K_d = 2 ζ ω_n m − d,  K_i = (ω_n / 10) K_p

    m = m33 − m23 m32 / m22 (yaw inertia with the sway coupling eliminated),
    d = −N_r. The desired heading is ``setpoint.course − β̂``, β̂ a low-pass
    estimate of the crab angle (course over ground − heading), so the loop
    regulates **course over ground** while moving and reduces to heading
    control below ``course_speed`` (β̂ decays to 0). This cascade is stable
    while the current is slower than the speed through the water; the slow
    β̂ filter keeps it decoupled from the fast heading loop, and β̂ is held
    while the reference turns (|r_d| ≥ 0.2 r_max) so the drift angle of a
    turn is not mistaken for crab. The reference turn rate is limited to
    min(r_max, lateral_accel_max / U_ref). A set-point slower than
    ``stop_speed`` holds the last desired heading.

    **Mixing.** Generalized-force models: saturation. Twin propellers: yaw
    moment first (differential thrust), the surge force clipped to what
    remains, then n = sign(T) √(|T| / k) (inverse of T = k n|n|).

    The output is always finite and within the model's input limits.
    """

    def __init__(
        self, params: USVParams, gains: USVAutopilotGains, *, native: bool | None = None
    ) -> None:
        self.params = params
        self.gains = gains
        # the compiled command (flexfollow._native, the same numbers): this class only,
        # where it was built and not turned off (``native``, default FLEXFOLLOW_NATIVE)
        self._kernel = (
            compiled.kernel("usv_autopilot", native) if type(self) is USVAutopilot else None
        )
        self._kernel_k: FloatArray | None = None
        self._kernel_of: tuple[USVParams, USVAutopilotGains] | None = None
        p, g = params, gains
        self._twin = p.actuation is Actuation.TWIN_PROPELLER
        self._u_lo, self._u_hi = p.input_min, p.input_max
        self._tx_lo, self._tx_hi = p.surge_force_range
        self._tn_max = p.yaw_moment_max
        if self._twin:
            self._t_lo, self._t_hi = p.thrust_range
        else:
            self._t_lo = self._t_hi = 0.0
        self._speed_top = steady_speed(p, self._tx_hi)
        # Speed PI (pole placement on m11 u̇ + d u = τ, ζ = 1).
        m11 = p.m11
        w = g.speed_bandwidth
        self._kp_u = max(2.0 * w * m11 + p.X_u, 0.2 * w * m11)
        self._ki_u = w * w * m11
        self._zu_max = g.integral_fraction * max(self._tx_hi, -self._tx_lo) / self._ki_u
        # Heading PID (pole placement on m ṙ + d r = τ_r).
        m_yaw = p.m33 - p.m23 * p.m32 / p.m22
        d_yaw = -p.N_r
        wn = g.heading_wn
        self._m_yaw = m_yaw
        self._d_yaw = d_yaw
        self._kp_r = m_yaw * wn * wn
        self._kd_r = max(2.0 * g.heading_zeta * wn * m_yaw - d_yaw, 0.0)
        self._ki_r = wn / 10.0 * self._kp_r
        self._zr_max = g.integral_fraction * self._tn_max / self._ki_r
        h = 0.5 * p.length
        self._yaw_quad = -p.N_rr + 0.5 * p.cross_flow * h**4
        # Internal state.
        self._started = False
        self._u_ref = 0.0
        self._z_u = 0.0
        self._ref = HeadingReference(
            g.ref_wn, g.ref_zeta, g.yaw_accel_max, where="USVAutopilot.reference"
        )
        self._z_r = 0.0
        self._psi_target = 0.0
        self._beta = 0.0

    @property
    def top_speed(self) -> float:
        """Straight-line top speed [m/s] at full surge force (the set-point clip)."""
        return self._speed_top

    def reset(self) -> None:
        """Forget integrators and references (they restart from the next state)."""
        self._started = False

    def _crab(self, vn: float, ve: float, sog: float, psi: float) -> float:
        if sog <= self.gains.course_speed:
            return 0.0
        cm = self.gains.crab_max
        b = _wrap_pi(math.atan2(ve, vn) - psi)
        return -cm if b < -cm else (cm if b > cm else b)

    def _constants(self) -> FloatArray:
        """What the compiled command reads (``_native.c``, ``usv_autopilot``), in its order."""
        p, g = self.params, self.gains
        lo, hi = self._u_lo, self._u_hi
        k = (
            g.stop_speed, self._speed_top, g.speed_time_constant, g.accel_max, p.m11, p.X_u,
            p.X_uu, p.X_uuu, self._kp_u, self._ki_u, self._zu_max, g.yaw_rate_max,
            g.lateral_accel_max, self._m_yaw, self._d_yaw, self._yaw_quad, self._kp_r,
            self._kd_r, self._ki_r, self._zr_max, 1.0 if self._twin else 0.0, p.prop_arm,
            self._t_lo, self._t_hi, p.k_ahead, p.k_astern, self._tx_lo, self._tx_hi, lo[0],
            lo[1], hi[0], hi[1], g.crab_time_constant, g.course_speed, g.crab_max,
        )  # fmt: skip
        return np.array(k, dtype=np.float64)

    def command(self, t: float, dt: float, state: VehicleState, setpoint: Command) -> FloatArray:
        """Actuator command ``u`` for the next step of length ``dt`` [s] (compiled
        where it was built: the same numbers as :meth:`_command`, which runs
        wherever the kernel declines a call)."""
        # the kernel steps the reference model as HeadingReference.step does, reading
        # its constants at every call; another class of reference is Python's
        if self._kernel is not None and type(self._ref) is HeadingReference:
            of = self._kernel_of  # the constants follow a replaced params or gains
            if of is None or of[0] is not self.params or of[1] is not self.gains:
                self._kernel_k = self._constants()
                self._kernel_of = (self.params, self.gains)
            vn, ve, _ = state.velocity.tolist()
            out = self._kernel(
                self._kernel_k, self, self._ref, vn, ve, state.heading, state.yaw_rate,
                setpoint.speed, setpoint.course, dt,
            )  # fmt: skip
            if out is not None:
                return np.array(out)
        return self._command(t, dt, state, setpoint)

    def _command(self, t: float, dt: float, state: VehicleState, setpoint: Command) -> FloatArray:
        """:meth:`command` in Python (the reference the compiled one matches)."""
        g = self.gains
        vn, ve, _ = state.velocity.tolist()
        psi = state.heading
        r = state.yaw_rate
        sog = math.hypot(vn, ve)
        if not self._started:
            self._started = True
            self._u_ref = min(sog, self._speed_top)
            self._z_u = 0.0
            self._ref.reset(psi, r)
            self._z_r = 0.0
            self._psi_target = psi
            self._beta = self._crab(vn, ve, sog, psi)
        h = dt if dt > 0.0 and math.isfinite(dt) else 0.0

        # --- Speed reference (first order, acceleration limited).
        u_d = setpoint.speed
        if not math.isfinite(u_d) or u_d < g.stop_speed:
            u_d = 0.0
            moving = False
        else:
            u_d = min(u_d, self._speed_top)
            moving = True
        u_ref = self._u_ref
        du = (u_d - u_ref) / g.speed_time_constant
        du = -g.accel_max if du < -g.accel_max else (g.accel_max if du > g.accel_max else du)
        if h > 0.0:
            nxt = u_ref + h * du
            if (nxt - u_d) * (u_ref - u_d) < 0.0:  # never step across the set-point
                nxt = u_d
            self._u_ref = u_ref = nxt
        sigma = min(1.0, u_ref / g.stop_speed)
        # Speed over ground along the expected course ψ + β̂: equals the SOG when
        # the crab estimate has settled, and is negative when moving astern (a bare
        # SOG magnitude would let astern thrust run away).
        chi_hat = psi + self._beta
        e_u = vn * math.cos(chi_hat) + ve * math.sin(chi_hat) - u_ref
        p = self.params
        tau_x = p.m11 * du + (-p.X_u - p.X_uu * u_ref - p.X_uuu * u_ref * u_ref) * u_ref
        tau_x -= sigma * (self._kp_u * e_u + self._ki_u * self._z_u)

        # --- Heading reference (third order, rate and acceleration limited).
        chi_d = setpoint.course
        if moving and math.isfinite(chi_d):
            self._psi_target = (chi_d - self._beta) % _TAU
        ref = self._ref
        ref.step(self._psi_target, h, min(g.yaw_rate_max, g.lateral_accel_max / max(u_ref, 1e-6)))
        r_d = ref.rate
        e_psi = _wrap_pi(psi - ref.psi)
        e_r = r - r_d
        tau_n = (
            self._m_yaw * ref.accel
            + (self._d_yaw + self._yaw_quad * abs(r_d)) * r_d
            - self._kp_r * e_psi
            - self._kd_r * e_r
            - self._ki_r * self._z_r
        )

        # --- Mixing into actuator commands (with saturation flags).
        if not math.isfinite(tau_x):
            tau_x = 0.0
        if not math.isfinite(tau_n):
            tau_n = 0.0
        if self._twin:
            arm = p.prop_arm
            t_lo, t_hi = self._t_lo, self._t_hi
            dmax = t_hi - t_lo
            diff = tau_n / arm
            n_hi = diff > dmax
            n_lo = diff < -dmax
            diff = dmax if n_hi else (-dmax if n_lo else diff)
            s_lo = 2.0 * t_lo + abs(diff)
            s_hi = 2.0 * t_hi - abs(diff)
            x_hi = tau_x > s_hi
            x_lo = tau_x < s_lo
            tot = s_hi if x_hi else (s_lo if x_lo else tau_x)
            tp = min(max(0.5 * (tot + diff), t_lo), t_hi)
            ts = min(max(0.5 * (tot - diff), t_lo), t_hi)
            c1 = math.sqrt(tp / p.k_ahead) if tp >= 0.0 else -math.sqrt(-tp / p.k_astern)
            c2 = math.sqrt(ts / p.k_ahead) if ts >= 0.0 else -math.sqrt(-ts / p.k_astern)
        else:
            x_hi = tau_x > self._tx_hi
            x_lo = tau_x < self._tx_lo
            c1 = self._tx_hi if x_hi else (self._tx_lo if x_lo else tau_x)
            n_hi = tau_n > self._u_hi[1]
            n_lo = tau_n < self._u_lo[1]
            c2 = self._u_hi[1] if n_hi else (self._u_lo[1] if n_lo else tau_n)
        lo1, lo2 = self._u_lo
        hi1, hi2 = self._u_hi
        c1 = min(max(c1, lo1), hi1)
        c2 = min(max(c2, lo2), hi2)

        # --- Integrators (conditional integration + clamp), crab estimate.
        if h > 0.0:
            if sigma <= 0.0:
                self._z_u = 0.0
            elif not ((x_hi and e_u < 0.0) or (x_lo and e_u > 0.0)) and math.isfinite(e_u):
                z = self._z_u + h * e_u
                zm = self._zu_max
                self._z_u = -zm if z < -zm else (zm if z > zm else z)
            if not ((n_hi and e_psi < 0.0) or (n_lo and e_psi > 0.0)) and math.isfinite(e_psi):
                z = self._z_r + h * e_psi
                zm = self._zr_max
                self._z_r = -zm if z < -zm else (zm if z > zm else z)
            if abs(self._ref.rate) < 0.2 * g.yaw_rate_max:  # turning drift is not crab: hold
                k = min(1.0, h / g.crab_time_constant)
                b = self._beta
                self._beta = b + k * _wrap_pi(self._crab(vn, ve, sog, psi) - b)
        return np.array([c1, c2])


# --------------------------------------------------------------------------
# Parameter sets
# --------------------------------------------------------------------------


def otter_params() -> USVParams:
    """Maritime Robotics Otter USV, 3-DOF reduction of Fossen's ``otter.py``.

    Source: T. I. Fossen, PythonVehicleSimulator ``vehicles/otter.py``
    (Fossen 2021). Hull 55 kg + 25 kg payload, L 2.0 m; M_RB about the CO
    with the payload-corrected CG, best-practice added mass
    (X_u̇ = −0.1 m, Y_v̇ = −1.5 m, N_ṙ = −1.7 I_g,zz). Damping: X_u from the
    bollard pull and 6 kn design speed (−24.4 g / U_max), Y_v from a 1 s sway
    time constant, N_r from a 1 s yaw time constant, N_|r|r = 10 N_r and
    cross-flow drag of one pontoon (B 0.25 m, draft T 0.195 m, Hoerner
    C_d ≈ 1.004 at B/2T = 0.64, ρ 1026) as in ``otter.py``. Propellers at
    y = ±0.395 m, k = 0.02216/2 ahead and 0.01289/2 astern, n limits from
    the bollard pulls 24.4 g and 13.6 g (two propellers), T_n = 0.1 s.
    The propeller rate limit (500 rad/s²) is an assumption, not from the source.
    """
    m, mp = 55.0, 25.0
    m_tot = m + mp
    length = 2.0
    x_g = (m * 0.2 + mp * 0.05) / m_tot  # CG x with payload at x = 0.05 m [m]
    i_g = m * (0.25 * length) ** 2 + m * x_g**2 + mp * 0.05**2  # I_z about the CG [kg m²]
    n_rdot = -1.7 * i_g
    m33 = i_g + m_tot * x_g**2 - n_rdot
    m22 = m_tot + 1.5 * m
    u_max = 6.0 * 0.5144  # design speed [m/s]
    draft = (m_tot / 1025.0) / (2.0 * 0.4 * 0.25 * length)
    k_ahead, k_astern = 0.02216 / 2.0, 0.01289 / 2.0
    n_min = -math.sqrt(0.5 * 13.6 * _G / k_astern)  # astern bollard pull 13.6 kgf for two
    n_max = math.sqrt(0.5 * 24.4 * _G / k_ahead)  # ahead bollard pull 24.4 kgf for two
    return USVParams(
        name="Otter USV",
        m11=m_tot + 0.1 * m,
        m22=m22,
        m23=m_tot * x_g,
        m32=m_tot * x_g,
        m33=m33,
        X_u=-24.4 * _G / u_max,
        Y_v=-m22 / 1.0,
        N_r=-m33 / 1.0,
        N_rr=-10.0 * m33,
        cross_flow=0.5 * 1026.0 * draft * 1.004,
        length=length,
        actuation=Actuation.TWIN_PROPELLER,
        input_min=(n_min, n_min),
        input_max=(n_max, n_max),
        actuator_time_constant=(0.1, 0.1),
        actuator_rate_limit=(500.0, 500.0),
        prop_arm=0.395,
        k_ahead=k_ahead,
        k_astern=k_astern,
        tow_point=(-0.5 * length, 0.0, 0.0),
    )


def cybership2_params() -> USVParams:
    """CyberShip II (1:70 supply-ship model), Skjetne, Smogeli & Fossen (2004).

    Source: R. Skjetne, Ø. N. Smogeli, T. I. Fossen, "A nonlinear ship
    manoeuvering model: identification and adaptive control with experiments
    for a model ship", Modeling, Identification and Control 25(1):3-27, 2004:
    m 23.8 kg, I_z 1.760 kg m², x_g 0.046 m, X_u̇ −2.0, Y_v̇ −10.0, N_ṙ −1.0
    (Y_ṙ = N_v̇ = 0) and the full nonlinear damping set. Actuation is reduced
    to a generalized surge force and yaw moment (our choice, not the ship's
    propellers/rudders/bow thruster): τ_u ∈ [−10, 10] N (top speed 1.09 m/s;
    1.0 m/s needs 7.9 N), τ_r ∈ [−2.5, 2.5] N m, lag 0.1 s, rates 50 N/s and
    10 N m/s (assumptions).

    Why 2.5 N m and not the 1.5 N m of the COLAV simulator's CS2 limits: the
    hull is directionally unstable (Munk moment (m22 − m11) u v and the large
    Y_r), and a steady turn at 1 m/s needs a *counter* moment of 1.1 N m at
    2°/s and 1.6 N m at 5°/s; with 1.5 N m the closed loop loses the hull
    into a 50°/s spin at 1.0 m/s. 2.5 N m is roughly what the two rudders give
    at 1 m/s with the CS2 rudder lift coefficients of the NTNU COLAV simulator
    (2 × 0.549 m × 1.75 N × u_rud² at 35°, u_rud ≈ 1.13 m/s in the slipstream).
    """
    m, x_g = 23.8, 0.046
    return USVParams(
        name="CyberShip II",
        m11=m + 2.0,
        m22=m + 10.0,
        m23=m * x_g,
        m32=m * x_g,
        m33=1.760 + 1.0,
        X_u=-0.72253,
        X_uu=-1.32742,
        X_uuu=-5.86643,
        Y_v=-0.88965,
        Y_vv=-36.47287,
        Y_rv=-0.805,
        Y_r=-7.250,
        Y_vr=-0.845,
        Y_rr=-3.450,
        N_v=0.03130,
        N_vv=3.95645,
        N_rv=0.130,
        N_r=-1.900,
        N_vr=0.080,
        N_rr=-0.750,
        length=1.255,
        actuation=Actuation.FORCE,
        input_min=(-10.0, -2.5),
        input_max=(10.0, 2.5),
        actuator_time_constant=(0.1, 0.1),
        actuator_rate_limit=(50.0, 10.0),
        tow_point=(-0.5 * 1.255, 0.0, 0.0),
    )


TELEMETRON_R_MAX = math.radians(15.0)
"""Telemetron's yaw-rate limit in the NTNU COLAV simulator [rad/s]."""


def telemetron_params() -> USVParams:
    """A plausible ~8.5 m USV (Telemetron numbers): a stand-in for the paper's ~10 m
    waterjet boats, not a waterjet model.

    Source: the Telemetron parameters of the NTNU COLAV simulator
    (Tengesdal et al.): M_RB = diag(3980, 3980, 19703) with no added mass,
    D_l = diag(50, 200, 1281), D_q = diag(135, 2000, 0), F_x ∈ [−6550, 13100]
    N, r_max 15°/s, U_max 10 m/s (top speed here 9.67 m/s). That simulator
    clips r at r_max as a state bound; here r_max emerges from the
    dynamics instead: with no coupling into yaw (m11 = m22, diagonal D) the
    steady yaw rate is τ_r / 1281, so the yaw moment limit is
    1281 · 15°/s ≈ 335 N m. Its cubic yaw damping (not on the design page) is
    left out. Actuator lags 0.5 s and rates 10 kN/s, 500 N m/s are assumptions.
    """
    return USVParams(
        name="Telemetron-like 8.5 m USV (stand-in)",
        m11=3980.0,
        m22=3980.0,
        m23=0.0,
        m32=0.0,
        m33=19703.0,
        X_u=-50.0,
        X_uu=-135.0,
        Y_v=-200.0,
        Y_vv=-2000.0,
        N_r=-1281.0,
        length=8.45,
        actuation=Actuation.FORCE,
        input_min=(-6550.0, -1281.0 * TELEMETRON_R_MAX),
        input_max=(13100.0, 1281.0 * TELEMETRON_R_MAX),
        actuator_time_constant=(0.5, 0.5),
        actuator_rate_limit=(10000.0, 500.0),
        tow_point=(-0.5 * 8.45, 0.0, 0.0),
    )


OTTER_GAINS = USVAutopilotGains(
    speed_bandwidth=1.0,
    speed_time_constant=1.5,
    accel_max=0.5,
    heading_wn=2.5,
    heading_zeta=1.0,
    ref_wn=0.5,
    ref_zeta=1.0,
    yaw_rate_max=math.radians(10.0),
    yaw_accel_max=0.5,
    lateral_accel_max=1.0,
    crab_time_constant=5.0,
    crab_max=math.radians(60.0),
    course_speed=0.3,
    stop_speed=0.05,
)
"""Otter: ω_n 2.5, ζ 1, ω_d 0.5, r_max 10°/s as Fossen's ``otter.py``; speed loop ours."""

CYBERSHIP2_GAINS = USVAutopilotGains(
    speed_bandwidth=0.8,
    speed_time_constant=2.0,
    accel_max=0.1,
    heading_wn=2.0,
    heading_zeta=1.0,
    ref_wn=0.5,
    ref_zeta=1.0,
    yaw_rate_max=math.radians(10.0),
    yaw_accel_max=0.2,
    lateral_accel_max=0.1,
    crab_time_constant=15.0,
    crab_max=math.radians(60.0),
    course_speed=0.1,
    stop_speed=0.02,
)
"""CyberShip II: ω_n 2.0 (τ_r ≤ 2.5 N m gives ≈ 0.9 rad/s² of yaw acceleration; the
reference acceleration is capped at 0.2 rad/s²); the reference turn rate is limited to
0.1 m/s² / U (5.7°/s at 1 m/s) because the unstable hull needs a counter moment that grows
with speed and turn rate (see :func:`cybership2_params`). Its sway mode is
slow (m22 / −Y_v ≈ 38 s at low speed), so the drift after a turn decays slowly; a 15 s
crab filter keeps the course loop from chasing it."""

TELEMETRON_GAINS = USVAutopilotGains(
    speed_bandwidth=0.5,
    speed_time_constant=3.0,
    accel_max=0.5,
    heading_wn=0.5,
    heading_zeta=1.0,
    ref_wn=0.25,
    ref_zeta=1.0,
    yaw_rate_max=math.radians(11.5),
    yaw_accel_max=0.01,
    lateral_accel_max=2.0,
    crab_time_constant=10.0,
    crab_max=math.radians(60.0),
    course_speed=1.0,
    stop_speed=0.2,
)
"""Telemetron stand-in: yaw inertia 19703 kg m² against 335 N m leaves ≈ 0.017 rad/s² and
a 15 s yaw time constant, so the reference is slow (ω_d 0.25, 0.01 rad/s², 11.5°/s, which
keeps 80 N m of the 335 N m for acceleration at full rate) and ω_n is 0.5: a 90° course
change takes about 30 s, close to what the actuator limit allows."""


OTTER_RESPONSE = (1.4, 6.8)
"""(τ_u, τ_χ) [s] of the Otter behind its autopilot: 63 % of a speed step
1.5 → 2.25 m/s and of a 30° course step at 1.5 m/s (tests/vehicles/test_response.py)."""

CYBERSHIP2_RESPONSE = (1.95, 13.65)
"""(τ_u, τ_χ) [s] of CyberShip II: speed step 0.5 → 0.75 m/s, 30° course step at 0.5 m/s."""

TELEMETRON_RESPONSE = (3.2, 16.25)
"""(τ_u, τ_χ) [s] of the Telemetron stand-in: speed step 4.75 → 7.1 m/s, 30° course
step at 4.75 m/s."""


def _vehicle(
    params: USVParams,
    gains: USVAutopilotGains,
    max_speed: float,
    source: str,
    delay: float,
    response: tuple[float, float],
) -> Vehicle:
    return Vehicle(
        time_constant=response[0],
        course_time_constant=response[1],
        model=USVModel(params),
        make_autopilot=functools.partial(USVAutopilot, params, gains),
        command_delay=delay,
        planar=True,
        max_speed=max_speed,
        min_speed=0.0,
        source=source,
    )


def otter(command_delay: float = 0.0) -> Vehicle:
    """The Otter USV (2 m, twin propellers) with its speed + course autopilot."""
    return _vehicle(
        otter_params(),
        OTTER_GAINS,
        3.0,
        "Maritime Robotics Otter USV: 3-DOF reduction of T. I. Fossen, PythonVehicleSimulator "
        "vehicles/otter.py (Fossen 2021, Handbook of Marine Craft Hydrodynamics and Motion "
        "Control, 2nd ed., Wiley); speed loop and crab compensation added",
        command_delay,
        OTTER_RESPONSE,
    )


def cybership2(command_delay: float = 0.0) -> Vehicle:
    """CyberShip II (1.255 m model ship), generalized surge force / yaw moment inputs."""
    return _vehicle(
        cybership2_params(),
        CYBERSHIP2_GAINS,
        1.0,
        "CyberShip II: Skjetne, Smogeli & Fossen (2004), Modeling, Identification and "
        "Control 25(1):3-27; actuation reduced to saturated generalized forces (assumed limits)",
        command_delay,
        CYBERSHIP2_RESPONSE,
    )


def telemetron(command_delay: float = 0.0) -> Vehicle:
    """A ~8.5 m class USV: a plausible stand-in for ~10 m waterjet boats, not a waterjet model."""
    return _vehicle(
        telemetron_params(),
        TELEMETRON_GAINS,
        9.5,
        "A plausible stand-in, not a waterjet model: Telemetron (8.45 m) parameters of the "
        "NTNU COLAV simulator (Tengesdal et al.), generalized surge force / yaw moment inputs, "
        "yaw moment limit chosen for r_max 15 deg/s",
        command_delay,
        TELEMETRON_RESPONSE,
    )
