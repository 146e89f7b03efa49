"""The RK4 step: on floats where a model offers ẋ on floats, the same numbers as on arrays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexfollow.registry import VEHICLES
from flexfollow.sim.integrate import rk4_step, rk4_step_values, stepper
from flexfollow.vehicles.base import CALM, Environment, FloatDerivative
from flexfollow.vehicles.usv import USVModel, otter


def _random_case(
    model: object, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, Environment]:
    """A state near a trimmed one, a random input and a random environment."""
    x0 = model.initial_state(  # type: ignore[attr-defined]
        rng.normal(size=3) * 50.0, float(rng.uniform(0.0, 2.0 * math.pi)), 1.5
    )
    x = x0 + rng.normal(size=x0.size) * np.maximum(np.abs(x0), 1.0) * 0.3
    n_u = len(model.input_names)  # type: ignore[attr-defined]
    u = rng.normal(size=n_u) * np.maximum(np.abs(x0[-n_u:]), 1.0) * 2.0
    env = Environment(
        current=rng.normal(size=3) * 0.5,
        wind=rng.normal(size=3) * 5.0,
        force=rng.normal(size=3) * 100.0,
    )
    return x, u, env


@pytest.mark.parametrize("kind", sorted(VEHICLES))
def test_every_shipped_model_offers_its_derivative_on_floats(kind: str) -> None:
    model = VEHICLES[kind].factory(0.0).model
    assert isinstance(model, FloatDerivative)
    assert stepper(model, native=False).func is rk4_step_values  # type: ignore[attr-defined]


@pytest.mark.parametrize("kind", sorted(VEHICLES))
def test_the_float_step_gives_the_array_step_bit_for_bit(kind: str) -> None:
    # Seeded random states, inputs beyond saturation, currents, wind, tow forces.
    model = VEHICLES[kind].factory(0.0).model
    rng = np.random.default_rng(20261217)
    for _ in range(300):
        x, u, env = _random_case(model, rng)
        dt = float(rng.choice([0.01, 0.05, 0.1]))
        t = float(rng.uniform(0.0, 100.0))
        expected = rk4_step(model, t, x, u, env, dt)
        got = stepper(model, native=False)(t, x, u, env, dt)
        assert got.dtype == np.float64 and got.shape == x.shape
        assert np.array_equal(got, expected, equal_nan=True), (kind, x, u)
        assert np.array_equal(
            np.array(model.derivative_values(t, x.tolist(), u.tolist(), env)),
            model.derivative(t, x, u, env),
        )


def test_the_float_step_is_fourth_order() -> None:
    # Analytic cross-check on a model with a known solution: ẋ = −x, x(h) = e^{−h}.
    class Decay:
        name = "decay"
        state_names = ("x [-]",)
        input_names = ("u [-]",)
        tow_point = np.zeros(3)

        def derivative(
            self, t: float, x: np.ndarray, u: np.ndarray, env: Environment
        ) -> np.ndarray:
            return -x

        def derivative_values(
            self, t: float, x: list[float], u: list[float], env: Environment
        ) -> tuple[float, ...]:
            return (-x[0],)

    errors = []
    for h in (0.2, 0.1):
        x1 = stepper(Decay())(0.0, np.array([1.0]), np.zeros(1), CALM, h)  # type: ignore[arg-type]
        errors.append(abs(float(x1[0]) - math.exp(-h)))
    # local error O(h^5): halving h divides it by ~32
    assert 25.0 < errors[0] / errors[1] < 40.0


def test_a_model_that_replaces_derivative_alone_is_stepped_with_it() -> None:
    # A subclass overriding derivative (not derivative_values), a wrapper
    # delegating the rest, and an instance given its own derivative must not be
    # stepped with the float version they inherit or reach.
    class Doubled(USVModel):
        def derivative(
            self, t: float, x: np.ndarray, u: np.ndarray, env: Environment
        ) -> np.ndarray:
            return 2.0 * super().derivative(t, x, u, env)

    class Wrapped:
        def __init__(self) -> None:
            self._m = otter().model

        def __getattr__(self, name: str) -> object:
            return getattr(self._m, name)

        def derivative(
            self, t: float, x: np.ndarray, u: np.ndarray, env: Environment
        ) -> np.ndarray:
            return 2.0 * self._m.derivative(t, x, u, env)

    base = otter().model
    x = base.initial_state(np.zeros(3), 0.3, 1.5)
    u = np.array([30.0, 20.0])
    patched = otter().model  # an instance given its own derivative
    patched.derivative = lambda t, x, u, env: 2.0 * base.derivative(t, x, u, env)  # type: ignore[method-assign]
    for model in (Doubled(base.params), Wrapped(), patched):
        step = stepper(model)  # type: ignore[arg-type]
        assert step.func is rk4_step  # type: ignore[attr-defined]
        assert np.array_equal(step(0.0, x, u, CALM, 0.05), rk4_step(model, 0.0, x, u, CALM, 0.05))  # type: ignore[arg-type]
        assert not np.array_equal(step(0.0, x, u, CALM, 0.05), stepper(base)(0.0, x, u, CALM, 0.05))
