"""Time integration: the only place in flexfollow where simulated time advances.

The world steps every vehicle with classic fourth-order Runge-Kutta, holding
the actuator command constant over the step (zero-order hold, as a digital
autopilot does). RK4 is the integrator Fossen's PythonVehicleSimulator and
most marine simulators use at 0.02-0.1 s steps: its local error O(h⁵) is far
below the model uncertainty at these step sizes, and it needs no Jacobian.

Each built-in model's step also exists compiled (``flexfollow._native``, built
from ``_native.c`` at install where a C compiler is found): the same operations
in the same order, so the same numbers to the last bit, an Otter's step in
about a thirteenth of the time (the README's Performance section).
:func:`stepper` uses it where it was built (:data:`flexfollow.compiled.ENABLED`);
``FLEXFOLLOW_NATIVE=0`` in the environment turns it off.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Generic, TypeVar, cast

import numpy as np

from flexfollow import _checks, compiled, defaults
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.base import (
    CALM,
    Autopilot,
    Environment,
    FloatDerivative,
    NativeStep,
    Vehicle,
    VehicleModel,
)

FloatArray = _checks.FloatArray
T = TypeVar("T")


def rk4_step(
    model: VehicleModel, t: float, x: FloatArray, u: FloatArray, env: Environment, dt: float
) -> FloatArray:
    """One RK4 step of ẋ = f(t, x, u, env) with u and env held over [t, t + dt]."""
    f = model.derivative
    h2 = 0.5 * dt
    k1 = f(t, x, u, env)
    k2 = f(t + h2, x + h2 * k1, u, env)
    k3 = f(t + h2, x + h2 * k2, u, env)
    k4 = f(t + dt, x + dt * k3, u, env)
    return x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)


Stepper = Callable[[float, FloatArray, FloatArray, Environment, float], FloatArray]
"""``step(t, x, u, env, dt) -> x(t + dt)``: one RK4 step of one model (:func:`stepper`)."""


def rk4_step_values(
    model: FloatDerivative, t: float, x: FloatArray, u: FloatArray, env: Environment, dt: float
) -> FloatArray:
    """:func:`rk4_step` with the model's ẋ on floats (``derivative_values``): the
    same operations in the same order on each element, so the same numbers to the
    last bit, without the dozen array operations on a 6-11-element state (a third
    of an Otter's step)."""
    f = model.derivative_values
    h2 = 0.5 * dt
    xs = x.tolist()
    us = u.tolist()
    k1 = f(t, xs, us, env)
    k2 = f(t + h2, [a + h2 * b for a, b in zip(xs, k1, strict=True)], us, env)
    k3 = f(t + h2, [a + h2 * b for a, b in zip(xs, k2, strict=True)], us, env)
    k4 = f(t + dt, [a + dt * b for a, b in zip(xs, k3, strict=True)], us, env)
    c = dt / 6.0
    return np.array(
        [
            a + c * (b1 + 2.0 * (b2 + b3) + b4)
            for a, b1, b2, b3, b4 in zip(xs, k1, k2, k3, k4, strict=True)
        ]
    )


def native_step(model: NativeStep, fallback: Stepper) -> Stepper:
    """The compiled RK4 step of ``model`` (its :class:`NativeKernel`) as a
    :data:`Stepper`. Where the kernel declines (an argument not a float64 array
    of the model's sizes, or a step the Python arithmetic would refuse with an
    exception: ``_native.c``), ``fallback``, the same step in Python, gives its
    numbers or its exception. A ``model.params`` replaced after this call is
    read again, as the Python step reads it at every call."""
    kernel = model.native_kernel()
    run = compiled.kernel(kernel.name, enabled=True)
    if run is None:
        raise RuntimeError(f"flexfollow._native is {compiled.STATUS}")
    if kernel.constants.size != compiled.constants(kernel.name):
        raise ValueError(
            f"{type(model).__name__}.native_kernel(): {kernel.constants.size} constants, "
            f"the kernel {kernel.name!r} reads {compiled.constants(kernel.name)}"
        )
    k = kernel.constants
    n = kernel.state_size
    params = getattr(model, "params", None)
    empty = np.empty

    def step(t: float, x: FloatArray, u: FloatArray, env: Environment, dt: float) -> FloatArray:
        nonlocal k, params
        if params is not getattr(model, "params", None):  # replaced: its constants
            k = model.native_kernel().constants
            params = getattr(model, "params", None)
        out = empty(n)
        if run(k, x, u, env.current, env.wind, env.force, dt, out):
            return out
        return fallback(t, x, u, env, dt)

    return step


def stepper(model: VehicleModel, *, native: bool | None = None) -> Stepper:
    """The RK4 step of ``model``, chosen once: on floats (:func:`rk4_step_values`)
    when the class that defines its ``derivative`` also defines
    ``derivative_values`` (:class:`~flexfollow.vehicles.base.FloatDerivative`),
    else :func:`rk4_step` on arrays. A subclass or a wrapper that replaces
    ``derivative`` alone, or an instance given its own ``derivative``, is
    therefore stepped with that ``derivative``, never with a
    ``derivative_values`` it inherited or delegates to. The step on floats is
    compiled (:func:`native_step`) when that same class also defines
    ``native_kernel`` (:class:`~flexfollow.vehicles.base.NativeStep`) and
    ``native`` (default :data:`flexfollow.compiled.ENABLED`) is true: the same
    numbers either way."""
    if "derivative" in getattr(model, "__dict__", {}):
        return partial(rk4_step, model)
    owners = type(model).__mro__
    arrays = next((k for k in owners if "derivative" in vars(k)), None)
    floats = next((k for k in owners if "derivative_values" in vars(k)), None)
    if floats is not None and floats is arrays:
        on_floats = partial(rk4_step_values, cast(FloatDerivative, model))
        kernels = next((k for k in owners if "native_kernel" in vars(k)), None)
        use = (compiled.ENABLED if native is None else native) and compiled.native is not None
        own = getattr(model, "__dict__", {})
        if use and kernels is floats and "derivative_values" not in own:
            return native_step(cast(NativeStep, model), on_floats)
        return on_floats
    return partial(rk4_step, model)


class CommandDelay(Generic[T]):
    """A pure transport delay of ``steps`` simulator steps (set-points or actuator commands).

    The first ``steps`` outputs repeat the initial item (what the receiver
    holds until the first command arrives).
    """

    def __init__(self, delay: float, dt: float, initial: T) -> None:
        value = _checks.at_least("command delay", delay, 0.0)
        steps = value / dt
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(
                f"command delay must be a whole number of steps of {dt:g} s, got {delay!r} s"
            )
        self.steps = round(steps)
        self._fifo: deque[T] = deque([initial] * self.steps)

    def push(self, item: T) -> T:
        """Insert this step's item and return the one to apply now."""
        if self.steps == 0:
            return item
        self._fifo.append(item)
        return self._fifo.popleft()


@dataclass(frozen=True)
class VehicleRun:
    """Result of :func:`run_vehicle`: preallocated, labelled arrays.

    Attributes:
        time: (T,) [s].
        state: (T, n) model states, columns named by ``state_names``.
        position: (T, 3) NED [m]; velocity: (T, 3) NED over ground [m/s];
        heading: (T,) [rad]; command: (T, m) actuator commands actually applied.
    """

    time: FloatArray
    state: FloatArray
    position: FloatArray
    velocity: FloatArray
    heading: FloatArray
    command: FloatArray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]


def run_vehicle(
    vehicle: Vehicle,
    x0: FloatArray,
    setpoint: Callable[[float, VehicleState], Command],
    duration: float,
    dt: float = defaults.STEP,
    env: Environment = CALM,
    autopilot: Autopilot | None = None,
) -> VehicleRun:
    """Closed-loop run of one vehicle: set-point → delay → autopilot → delay → model.

    This is the single-vehicle core of the world loop, used to test models
    and autopilots against their reference responses.
    """
    dt = _checks.at_least("dt", dt, 0.0, strict=True)
    n_steps = round(_checks.at_least("duration", duration, 0.0) / dt)
    model = vehicle.model
    step = stepper(model)
    pilot = autopilot if autopilot is not None else vehicle.make_autopilot()
    x = np.asarray(x0, dtype=np.float64).copy()
    n_u = len(model.input_names)
    time = np.arange(n_steps + 1, dtype=np.float64) * dt
    states = np.empty((n_steps + 1, x.size))
    pos = np.empty((n_steps + 1, 3))
    vel = np.empty((n_steps + 1, 3))
    head = np.empty(n_steps + 1)
    cmds = np.full((n_steps + 1, n_u), np.nan)
    sp_delay: CommandDelay[Command] | None = None
    act_delay: CommandDelay[FloatArray] | None = None
    for k in range(n_steps + 1):
        t = float(time[k])
        obs = model.observe(x, env)
        states[k] = x
        pos[k] = obs.position
        vel[k] = obs.velocity
        head[k] = obs.heading
        if k == n_steps:
            break
        sp = setpoint(t, obs)
        if sp_delay is None:
            sp_delay = CommandDelay(vehicle.command_delay, dt, sp)
        u = np.asarray(pilot.command(t, dt, obs, sp_delay.push(sp)), dtype=np.float64)
        if act_delay is None:
            act_delay = CommandDelay(vehicle.actuator_delay, dt, u)
        u_applied = act_delay.push(u)
        cmds[k] = u_applied
        x = step(t, x, u_applied, env, dt)
    return VehicleRun(
        time=time,
        state=states,
        position=pos,
        velocity=vel,
        heading=head,
        command=cmds,
        state_names=tuple(model.state_names),
        input_names=tuple(model.input_names),
    )
