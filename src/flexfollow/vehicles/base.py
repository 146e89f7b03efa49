"""The three layers of a simulated vehicle: model, actuators, autopilot.

* **Model** — a pure function ``ẋ = f(t, x, u, env)``: no integration, no
  hidden state, no randomness. Actuator dynamics (time constants, rate
  limits) are states inside ``x``; saturation is applied to ``u`` inside f.
  Each model module exposes its f as a module-level function taking a frozen
  parameter dataclass, and a :class:`VehicleModel` object wrapping it. A
  model may also offer f on plain floats (:class:`FloatDerivative`, the same
  arithmetic without the array round trips), which the integrator then uses.
  A built-in model also names its compiled RK4 step (:class:`NativeStep`),
  the same numbers again, which the integrator prefers where it was built.
* **Autopilot** — turns a velocity set-point (:class:`~flexfollow.state.Command`)
  into the model's actuator command vector ``u``. It is stateful (integrators,
  reference models) and runs once per simulator step.
* **Delays** — pure transport delays applied by the simulator and declared
  on :class:`Vehicle`: ``command_delay`` on the velocity set-point between the
  guidance law and the autopilot (radio link, middleware, the autopilot's
  input handling: the paper's "time delay between controller output and
  response"), and ``actuator_delay`` between autopilot and actuators.

The simulator (``flexfollow.sim``) owns integration (RK4, zero-order hold on
``u`` over a step) and is the only place time advances.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from flexfollow import _checks
from flexfollow.parameters import VehicleResponse
from flexfollow.state import Command, VehicleState

FloatArray = _checks.FloatArray

_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


@dataclass(frozen=True)
class Environment:
    """What the world imposes on a vehicle during one step (NED, SI).

    Attributes:
        current: (3,) water velocity [m/s] (marine models use relative velocity).
        wind: (3,) air velocity [m/s] (multirotor drag).
        force: (3,) external force [N] acting at the vehicle's tow point (a
            sweep cable, for instance); zero when nothing is attached.
    """

    current: FloatArray = field(default_factory=lambda: _ZERO3)
    wind: FloatArray = field(default_factory=lambda: _ZERO3)
    force: FloatArray = field(default_factory=lambda: _ZERO3)


CALM = Environment()
"""No current, no wind, no external force."""


class VehicleModel(Protocol):
    """Pure dynamics of one vehicle type with one parameter set.

    ``state_names`` / ``input_names`` label the entries of ``x`` and ``u``
    (units in brackets, e.g. ``"u [m/s]"``) so results and logs are
    self-describing.
    """

    name: str
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    tow_point: FloatArray
    """(3,) body-frame point [m] where ``Environment.force`` acts."""

    def derivative(self, t: float, x: FloatArray, u: FloatArray, env: Environment) -> FloatArray:
        """ẋ = f(t, x, u, env). Must not mutate its arguments."""
        ...

    def observe(self, x: FloatArray, env: Environment) -> VehicleState:
        """The true navigation state (NED position, velocity over ground, heading, yaw rate)."""
        ...

    def initial_state(
        self, position: FloatArray, heading: float = 0.0, speed: float = 0.0
    ) -> FloatArray:
        """A state vector at ``position`` [m], ``heading`` [rad], forward ``speed`` [m/s]
        through the water, actuators trimmed for that speed where the model allows."""
        ...


@runtime_checkable
class FloatDerivative(Protocol):
    """The optional capability of a :class:`VehicleModel`: ẋ = f(t, x, u, env) on
    plain floats, the same numbers as ``derivative`` bit for bit (each in-tree
    model's ``derivative`` is this function's result as an array).

    An RK4 step on floats (:func:`flexfollow.sim.integrate.stepper`) skips
    the array arithmetic that costs a third of a step on these 6-11-state
    models. The simulator looks for it once per body, and uses it only where
    the class that defines ``derivative`` defines it too: a model without it,
    or a subclass or wrapper that replaces ``derivative`` alone, is stepped with
    ``derivative``.
    """

    def derivative_values(
        self, t: float, x: Sequence[float], u: Sequence[float], env: Environment
    ) -> tuple[float, ...]:
        """ẋ as a tuple of floats for the state ``x`` and input ``u`` as floats."""
        ...


@dataclass(frozen=True)
class NativeKernel:
    """A model's compiled RK4 step in ``flexfollow._native`` (``_native.c``).

    Attributes:
        name: the kernel's function name there (``"usv_rk4"``, ...).
        constants: the model's parameters as float64, in the order the kernel
            reads them (each model module builds it from its parameter set).
        state_size: the length of the model's state ``x``.
    """

    name: str
    constants: FloatArray
    state_size: int

    def __post_init__(self) -> None:
        k = np.array(self.constants, dtype=np.float64)  # a copy: the kernel reads it as is
        k.setflags(write=False)
        object.__setattr__(self, "constants", k)


@runtime_checkable
class NativeStep(Protocol):
    """The optional capability of a :class:`FloatDerivative` model: its RK4 step
    compiled (:class:`NativeKernel`), the same operations in the same order as
    ``derivative_values`` under :func:`flexfollow.sim.integrate.rk4_step_values`,
    so the same numbers to the last bit (tests/sim/test_native.py). Used by
    :func:`~flexfollow.sim.integrate.stepper` only where the class that defines
    ``derivative`` and ``derivative_values`` defines this too."""

    def native_kernel(self) -> NativeKernel:
        """The compiled step of this model with its parameters."""
        ...


class Autopilot(Protocol):
    """Turns a velocity set-point into actuator commands for one model."""

    def command(self, t: float, dt: float, state: VehicleState, setpoint: Command) -> FloatArray:
        """Actuator command ``u`` for the next step of length ``dt`` [s]."""
        ...


@dataclass(frozen=True)
class Vehicle:
    """A simulated vehicle: model + autopilot factory + command delay.

    Attributes:
        model: the pure dynamics.
        make_autopilot: builds a fresh autopilot for a run (autopilots hold state).
        command_delay: transport delay [s] of the velocity set-point from the
            controller to the autopilot.
        actuator_delay: transport delay [s] from the autopilot's output to
            the actuators (small on real hardware; default 0).
        planar: True for surface vehicles (guidance zeroes z).
        max_speed: the fastest steady speed [m/s] the vehicle reaches; a
            sensible ``Limits.u_max``.
        min_speed: the slowest speed [m/s] it can hold (AUVs cannot hover).
        source: where the parameter set comes from.
        time_constant: τ_u [s], time to 63 % of a speed step behind the
            vehicle's autopilot (measured in tests/vehicles/test_response.py).
        course_time_constant: τ_χ [s], time to 63 % of a 30° course step at
            half the top speed; None = ``time_constant``.
        accepts_acceleration: the autopilot adds ``Command.acceleration`` to
            its velocity loop (PX4 OFFBOARD, ArduPilot GUIDED).
        turn_rate, turn_radius, turn_delay: a slow turner's limits
            (:class:`~flexfollow.parameters.VehicleResponse`); None/None/0 for
            vehicles that turn within seconds.
        steers_heading: its autopilot steers the heading, not the course over
            ground, to the set-point (:class:`~flexfollow.parameters.VehicleResponse`).
    """

    model: VehicleModel
    make_autopilot: Callable[[], Autopilot]
    command_delay: float = 0.0
    actuator_delay: float = 0.0
    planar: bool = True
    max_speed: float = 1.0
    min_speed: float = 0.0
    source: str = ""
    time_constant: float = 1.0
    course_time_constant: float | None = None
    accepts_acceleration: bool = False
    turn_rate: float | None = None
    turn_radius: float | None = None
    turn_delay: float = 0.0
    steers_heading: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "command_delay",
            _checks.at_least("Vehicle.command_delay", self.command_delay, 0.0),
        )
        object.__setattr__(
            self,
            "max_speed",
            _checks.at_least("Vehicle.max_speed", self.max_speed, 0.0, strict=True),
        )
        object.__setattr__(
            self, "min_speed", _checks.at_least("Vehicle.min_speed", self.min_speed, 0.0)
        )
        object.__setattr__(
            self,
            "actuator_delay",
            _checks.at_least("Vehicle.actuator_delay", self.actuator_delay, 0.0),
        )
        # The response fields are validated once, by VehicleResponse (its errors name them).
        r = self.response
        for name in ("time_constant", "course_time_constant", "turn_rate", "turn_radius"):
            object.__setattr__(self, name, getattr(r, name))
        object.__setattr__(self, "turn_delay", r.turn_delay)
        object.__setattr__(self, "steers_heading", r.steers_heading)
        if self.min_speed > self.max_speed:
            raise ValueError(
                f"Vehicle.min_speed must be ≤ max_speed, got min_speed={self.min_speed!r} "
                f"> max_speed={self.max_speed!r}"
            )

    @property
    def response(self) -> VehicleResponse:
        """The vehicle's response, for :meth:`flexfollow.Gains.for_vehicle`."""
        return VehicleResponse(
            self.time_constant,
            self.command_delay,
            self.max_speed,
            course_time_constant=self.course_time_constant,
            accepts_acceleration=self.accepts_acceleration,
            turn_rate=self.turn_rate,
            turn_radius=self.turn_radius,
            turn_delay=self.turn_delay,
            steers_heading=self.steers_heading,
        )
