"""uSimMarine-like simple marine vehicle (MOOS-IvP) and a pMarinePID-like autopilot.

A continuous-time version of MOOS-IvP's ``uSimMarine`` kinematic engine
(``SimEngine::propagateSpeed`` / ``propagateHeading``), planar, state ``x``
(6,) = (n, e, ψ, u, T, δ)::

    Ṫ = (sat(T_c) − T) / τ_T            thrust T ∈ [0, 100]
    δ̇ = (sat(δ_c) − δ) / τ_δ            rudder δ ∈ [−100, 100]
    u* = (T / 20) · (1 − 0.85 |δ| / 100)             speed target [m/s] (thrust map
                                                      × turn-speed loss)
    u̇ = clamp((u* − u) / τ_u, −a_dec, a_acc) + F_x / m
    ψ̇ = δ · (70 / 100) · (1 + (T − 50) / 50) · π/180    (0 when u ≤ 0)
    ṅ = u cos ψ + c_n,   ė = u sin ψ + c_e              current added to the kinematics

uSimMarine's defaults: thrust factor 20 (100 % → 5 m/s), turn-speed loss
0.85, ``TURN_RATE`` = 70, ``MAX_DECELERATION`` = 0.5 m/s², no turning when
the speed is zero; positive rudder turns clockwise (starboard).

Differences from uSimMarine, all our choices: uSimMarine jumps to the target
speed within one step when the limits allow; here the speed approaches it
with τ_u = 0.5 s (smooth for RK4) and the acceleration is limited to
a_acc = 1.0 m/s² (uSimMarine's ``MAX_ACCELERATION`` defaults to "unlimited";
1 m/s² brings a small surface robot to 5 m/s in 5 s). Thrust and rudder are
first-order states (τ 0.1 s, near-instant as in uSimMarine) so the yaw rate
is a function of the state. ``Environment.force`` acts along the heading
only, through a nominal mass (30 kg, our choice); lateral force is neglected.
No thrust reversal (T ≥ 0).

Autopilot (:class:`SimpleMarineAutopilot`), like MOOS-IvP's ``pMarinePID``:
rudder = K_p e + K_i ∫e + K_d ė on the heading error e [deg] (defaults of the
MOOS-IvP example missions: YAW_PID_KP 1.2, KD 0, KI 0.3, integral limit 0.07,
MAXRUDDER 100), and thrust = SPEED_FACTOR (20) × speed, divided by the
turn-speed loss of the commanded rudder so the speed holds in turns
(``compensate_turn_loss``; pMarinePID does not do that) and clipped to
MAXTHRUST 100.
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

_TWO_PI = 2.0 * math.pi
_DEG = math.pi / 180.0

SOURCE = (
    "MOOS-IvP uSimMarine SimEngine (thrust/20 speed map, 0.85 turn-speed loss, TURN_RATE 70, "
    "MAX_DECELERATION 0.5) and pMarinePID example gains (YAW_PID_KP 1.2, KI 0.3, ilim 0.07)"
)


@dataclass(frozen=True)
class SimpleMarineParams:
    """uSimMarine-like parameters (see the module docstring).

    Attributes:
        thrust_factor: thrust [%] per m/s of target speed (uSimMarine 20).
        turn_loss: fraction of speed lost at full rudder (0.85).
        turn_rate: uSimMarine ``TURN_RATE`` in [0, 100]: deg/s of heading rate at
            full rudder and 50 % thrust, ×(100/100) (70).
        max_accel: acceleration limit [m/s²] (1.0, our choice).
        max_decel: deceleration limit [m/s²] (uSimMarine 0.5).
        tau_speed: speed time constant τ_u [s] (0.5, our choice).
        tau_thrust: thrust time constant [s] (0.1); tau_rudder: rudder [s] (0.1).
        mass: nominal mass [kg] for ``Environment.force`` (30, our choice).
        tow_point: (3,) body point [m] where the force acts (stern, −1 m).
    """

    thrust_factor: float = 20.0
    turn_loss: float = 0.85
    turn_rate: float = 70.0
    max_accel: float = 1.0
    max_decel: float = 0.5
    tau_speed: float = 0.5
    tau_thrust: float = 0.1
    tau_rudder: float = 0.1
    mass: float = 30.0
    tow_point: FloatArray = field(default_factory=lambda: np.array([-1.0, 0.0, 0.0]))

    def __post_init__(self) -> None:
        name = type(self).__name__
        for f in (
            "thrust_factor",
            "max_accel",
            "max_decel",
            "tau_speed",
            "tau_thrust",
            "tau_rudder",
            "mass",
        ):
            object.__setattr__(
                self, f, _checks.at_least(f"{name}.{f}", getattr(self, f), 0.0, strict=True)
            )
        object.__setattr__(
            self, "turn_loss", _checks.between(f"{name}.turn_loss", self.turn_loss, 0.0, 1.0)
        )
        object.__setattr__(
            self, "turn_rate", _checks.between(f"{name}.turn_rate", self.turn_rate, 0.0, 100.0)
        )
        object.__setattr__(self, "tow_point", _checks.vector(f"{name}.tow_point", self.tow_point))

    @property
    def speed_max(self) -> float:
        """Steady speed at 100 % thrust, rudder centred [m/s]."""
        return 100.0 / self.thrust_factor


USIM_MARINE = SimpleMarineParams()
"""uSimMarine defaults (5 m/s at full thrust)."""


def simple_marine_derivative(
    t: float, x: FloatArray, u: FloatArray, env: Environment, p: SimpleMarineParams
) -> FloatArray:
    """ẋ = f(t, x, u, env) of the uSimMarine-like vehicle.

    ``u`` = (thrust [%] in [0, 100], rudder [%] in [−100, 100]), saturated here.
    """
    return np.array(simple_marine_derivative_values(t, x.tolist(), u.tolist(), env, p))


def simple_marine_derivative_values(
    t: float, x: Sequence[float], u: Sequence[float], env: Environment, p: SimpleMarineParams
) -> tuple[float, ...]:
    """ẋ of :func:`simple_marine_derivative` on plain floats: ``x`` and ``u`` as sequences
    of floats, ẋ as a tuple (:func:`simple_marine_derivative` is this as an array)."""
    _n, _e, psi, us, th, rd = x
    tc, rc = u
    if tc > 100.0:
        tc = 100.0
    elif tc < 0.0:
        tc = 0.0
    if rc > 100.0:
        rc = 100.0
    elif rc < -100.0:
        rc = -100.0
    cn, ce, _cd = env.current.tolist()
    fn, fe, _fd = env.force.tolist()
    cps = math.cos(psi)
    sps = math.sin(psi)
    target = th / p.thrust_factor * (1.0 - p.turn_loss * abs(rd) * 0.01)
    du = (target - us) / p.tau_speed
    if du > p.max_accel:
        du = p.max_accel
    elif du < -p.max_decel:
        du = -p.max_decel
    du += (fn * cps + fe * sps) / p.mass
    r = rd * p.turn_rate * 0.01 * th * 0.02 * _DEG if us > 0.0 else 0.0
    return (
        us * cps + cn,
        us * sps + ce,
        r,
        du,
        (tc - th) / p.tau_thrust,
        (rc - rd) / p.tau_rudder,
    )


def turn_rate(p: SimpleMarineParams, thrust: float, rudder: float) -> float:
    """uSimMarine's heading rate [deg/s] for ``thrust`` [%] and ``rudder`` [%]."""
    return rudder * (p.turn_rate / 100.0) * (1.0 + (thrust - 50.0) / 50.0)


class SimpleMarineModel:
    """:class:`~flexfollow.vehicles.base.VehicleModel` of the uSimMarine-like vehicle."""

    state_names: tuple[str, ...] = (
        "n [m]",
        "e [m]",
        "psi [rad]",
        "u [m/s]",
        "thrust [%]",
        "rudder [%]",
    )
    input_names: tuple[str, ...] = ("thrust_cmd [%]", "rudder_cmd [%]")

    def __init__(self, params: SimpleMarineParams = USIM_MARINE, name: str = "simple_marine"):
        if not isinstance(params, SimpleMarineParams):
            raise TypeError(f"params must be SimpleMarineParams, got {type(params).__name__}")
        self.params = params
        self.name = name
        self.tow_point: FloatArray = params.tow_point

    def derivative(self, t: float, x: FloatArray, u: FloatArray, env: Environment) -> FloatArray:
        return simple_marine_derivative(t, x, u, env, self.params)

    def derivative_values(
        self, t: float, x: Sequence[float], u: Sequence[float], env: Environment
    ) -> tuple[float, ...]:
        """ẋ on floats (:class:`~flexfollow.vehicles.base.FloatDerivative`):
        :func:`simple_marine_derivative_values`."""
        return simple_marine_derivative_values(t, x, u, env, self.params)

    def native_kernel(self) -> NativeKernel:
        """The compiled RK4 step (:class:`~flexfollow.vehicles.base.NativeStep`)."""
        p = self.params
        k = (p.thrust_factor, p.turn_loss, p.tau_speed, p.max_accel, p.max_decel, p.mass,
             p.turn_rate, _DEG, p.tau_thrust, p.tau_rudder)  # fmt: skip
        return NativeKernel("simple_marine_rk4", np.array(k), len(self.state_names))

    def observe(self, x: FloatArray, env: Environment) -> VehicleState:
        n, e, psi, us, th, rd = x.tolist()
        cn, ce, _cd = env.current.tolist()
        r = math.radians(turn_rate(self.params, th, rd)) if us > 0.0 else 0.0
        return VehicleState.unchecked(
            position=np.array([n, e, 0.0]),
            velocity=np.array([us * math.cos(psi) + cn, us * math.sin(psi) + ce, 0.0]),
            heading=psi % _TWO_PI,
            yaw_rate=r,
        )

    def initial_state(
        self, position: FloatArray, heading: float = 0.0, speed: float = 0.0
    ) -> FloatArray:
        """At ``speed`` along ``heading``, thrust trimmed for it (≤ 100 %), rudder
        centred. The vehicle is planar: ``position[2]`` is ignored."""
        pn, pe, _pd = _checks.vector3("position", position)
        psi = _checks.finite("heading", heading)
        spd = _checks.at_least("speed", speed, 0.0)
        thrust = min(spd * self.params.thrust_factor, 100.0)
        return np.array([pn, pe, psi, spd, thrust, 0.0])


@dataclass(frozen=True)
class MarinePIDGains:
    """pMarinePID-like gains (MOOS-IvP example-mission defaults).

    Attributes:
        yaw_kp, yaw_ki, yaw_kd: heading PID on the error in degrees → rudder [%]
            (1.2, 0.3, 0.0).
        yaw_integral_limit: bound on the integral term K_i ∫e [% rudder] (0.07).
        max_rudder: rudder limit [%] (100); max_thrust: thrust limit [%] (100).
        speed_factor: thrust [%] per m/s (20).
        compensate_turn_loss: divide the thrust by the turn-speed loss of the
            commanded rudder (True; pMarinePID does not).
        turn_loss: the loss factor assumed for that compensation (0.85).
    """

    yaw_kp: float = 1.2
    yaw_ki: float = 0.3
    yaw_kd: float = 0.0
    yaw_integral_limit: float = 0.07
    max_rudder: float = 100.0
    max_thrust: float = 100.0
    speed_factor: float = 20.0
    compensate_turn_loss: bool = True
    turn_loss: float = 0.85

    def __post_init__(self) -> None:
        name = type(self).__name__
        for f in ("yaw_kp", "yaw_ki", "yaw_kd", "yaw_integral_limit"):
            object.__setattr__(self, f, _checks.at_least(f"{name}.{f}", getattr(self, f), 0.0))
        object.__setattr__(
            self, "max_rudder", _checks.between(f"{name}.max_rudder", self.max_rudder, 0.0, 100.0)
        )
        object.__setattr__(
            self, "max_thrust", _checks.between(f"{name}.max_thrust", self.max_thrust, 0.0, 100.0)
        )
        object.__setattr__(
            self,
            "speed_factor",
            _checks.at_least(f"{name}.speed_factor", self.speed_factor, 0.0, strict=True),
        )
        object.__setattr__(
            self, "turn_loss", _checks.between(f"{name}.turn_loss", self.turn_loss, 0.0, 0.99)
        )


MARINE_PID = MarinePIDGains()
"""pMarinePID example-mission gains."""


class SimpleMarineAutopilot:
    """Heading PID → rudder, speed → thrust map (pMarinePID-like).

    Output ``u`` = (thrust [%], rudder [%]), inside [0, max_thrust] × [±max_rudder].
    """

    def __init__(self, gains: MarinePIDGains = MARINE_PID) -> None:
        self.gains = gains
        self._int = 0.0
        self._psi_sp: float | None = None

    def command(self, t: float, dt: float, state: VehicleState, setpoint: Command) -> FloatArray:
        g = self.gains
        if self._psi_sp is None:
            self._psi_sp = state.heading
        if setpoint.speed > 1e-9:
            self._psi_sp = setpoint.course
        e = math.degrees(wrap_pi(self._psi_sp - state.heading))
        if g.yaw_ki > 0.0:
            lim = g.yaw_integral_limit / g.yaw_ki
            self._int = min(max(self._int + e * dt, -lim), lim)
        rudder = g.yaw_kp * e + g.yaw_ki * self._int - g.yaw_kd * math.degrees(state.yaw_rate)
        rudder = min(max(rudder, -g.max_rudder), g.max_rudder)
        thrust = g.speed_factor * setpoint.speed
        if g.compensate_turn_loss:
            thrust /= 1.0 - g.turn_loss * abs(rudder) * 0.01
        thrust = min(max(thrust, 0.0), g.max_thrust)
        return np.array([thrust, rudder])


def simple_marine(
    command_delay: float = 0.0,
    params: SimpleMarineParams = USIM_MARINE,
    gains: MarinePIDGains = MARINE_PID,
) -> Vehicle:
    """A uSimMarine-like surface vehicle with a pMarinePID-like autopilot (planar)."""
    model = SimpleMarineModel(params)
    return Vehicle(
        model=model,
        make_autopilot=lambda: SimpleMarineAutopilot(gains),
        command_delay=command_delay,
        planar=True,
        max_speed=min(params.speed_max, gains.max_thrust / gains.speed_factor),
        min_speed=0.0,
        source=SOURCE,
        time_constant=SIMPLE_MARINE_RESPONSE[0],
        course_time_constant=SIMPLE_MARINE_RESPONSE[1],
        steers_heading=True,  # pMarinePID steers DESIRED_HEADING = the set-point's course
    )


SIMPLE_MARINE_RESPONSE = (0.85, 0.95)
"""(τ_u, τ_χ) [s] of the uSimMarine-like vehicle behind its autopilot: 63 % of a
speed step 2.5 → 3.75 m/s and of a 30° course step at 2.5 m/s
(tests/vehicles/test_response.py)."""
