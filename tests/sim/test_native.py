"""The compiled kernels (``flexfollow._native``): each vehicle model's RK4 step and
the USV autopilot give the Python code's numbers to the last bit, its exceptions
where it raises, and the Python code runs for arguments the kernels do not take."""

from __future__ import annotations

import math
import os
from dataclasses import replace

import numpy as np
import pytest

from flexfollow import compiled
from flexfollow.registry import VEHICLES
from flexfollow.sim import integrate
from flexfollow.sim.integrate import rk4_step_values, stepper
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.base import CALM, Environment, NativeKernel, NativeStep
from flexfollow.vehicles.multirotor import MultirotorModel
from flexfollow.vehicles.usv import USVAutopilot, USVModel, otter

BUILT = compiled.native is not None
if os.environ.get("FLEXFOLLOW_REQUIRE_NATIVE") == "1" and not BUILT:  # .ci/run sets it
    raise RuntimeError(
        "flexfollow._native was not built: the install found no C compiler "
        "(unset FLEXFOLLOW_REQUIRE_NATIVE to test the Python steps alone)"
    )
pytestmark = pytest.mark.skipif(not BUILT, reason="flexfollow._native not built (no C compiler)")

KINDS = sorted(VEHICLES)


def _model(kind: str) -> NativeStep:
    model = VEHICLES[kind].factory(0.0).model
    assert isinstance(model, NativeStep), kind
    return model


def _pair(kind: str) -> tuple[integrate.Stepper, integrate.Stepper]:
    """(compiled, Python) steps of ``kind``."""
    model = _model(kind)
    return stepper(model, native=True), stepper(model, native=False)  # type: ignore[arg-type]


def _both_raise(exc: type[BaseException], fast: object, slow: object, *args: object) -> None:
    """The Python step (or method) ``slow`` raises ``exc`` on ``args``, and so does
    the compiled ``fast``."""
    for fn in (slow, fast):
        with pytest.raises(exc):
            fn(*args)  # type: ignore[operator]


def _agree(fast: object, slow: object, *args: object) -> None:
    """``fast`` gives ``slow``'s numbers on ``args`` (NaN where it has NaN), or
    raises the exception type ``slow`` raises."""
    try:
        expected = slow(*args)  # type: ignore[operator]
    except (ArithmeticError, ValueError, TypeError) as exc:
        with pytest.raises(type(exc)):
            fast(*args)  # type: ignore[operator]
    else:
        assert np.array_equal(fast(*args), expected, equal_nan=True)  # type: ignore[operator]


def _wide_case(
    model: object, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, Environment]:
    """A state anywhere in the physical range, inputs far beyond saturation."""
    x0 = model.initial_state(  # type: ignore[attr-defined]
        rng.normal(size=3) * 500.0, float(rng.uniform(-10.0, 10.0)), float(rng.uniform(0.0, 3.0))
    )
    scale = np.maximum(np.abs(x0), 1.0) * rng.choice([0.01, 0.3, 3.0])
    x = x0 + rng.normal(size=x0.size) * scale
    n_u = len(model.input_names)  # type: ignore[attr-defined]
    u = rng.normal(size=n_u) * np.maximum(np.abs(x0[-n_u:]), 1.0) * rng.choice([0.1, 2.0, 50.0])
    env = Environment(
        current=rng.normal(size=3) * 0.5,
        wind=rng.normal(size=3) * 5.0,
        force=rng.normal(size=3) * rng.choice([0.0, 100.0]),
    )
    return x, u, env


@pytest.mark.parametrize("kind", KINDS)
def test_every_shipped_model_is_stepped_compiled(kind: str) -> None:
    fast, slow = _pair(kind)
    assert fast.__qualname__.startswith("native_step")
    assert slow.func is rk4_step_values  # type: ignore[attr-defined]
    kernel = _model(kind).native_kernel()
    assert kernel.constants.dtype == np.float64 and not kernel.constants.flags.writeable
    assert kernel.state_size == len(_model(kind).state_names)  # type: ignore[attr-defined]


@pytest.mark.parametrize("kind", KINDS)
def test_the_compiled_step_gives_the_python_step_bit_for_bit(kind: str) -> None:
    model = _model(kind)
    fast, slow = _pair(kind)
    rng = np.random.default_rng(20261218)
    for _ in range(3000):
        x, u, env = _wide_case(model, rng)
        dt = float(rng.choice([0.001, 0.01, 0.05, 0.1, 0.5]))
        t = float(rng.uniform(0.0, 1000.0))
        expected = slow(t, x, u, env, dt)
        got = fast(t, x, u, env, dt)
        assert got.dtype == np.float64 and got.shape == x.shape
        assert np.array_equal(got, expected, equal_nan=True), (kind, x.tolist(), u.tolist())


def test_the_usv_cross_flow_branches_and_actuator_kinds_match() -> None:
    # The Otter (twin propellers, cross-flow drag) with sway and yaw such that
    # the flow along the hull changes sign (v − h r < 0 < v + h r) and such that
    # it does not, and the force-actuated Cybership II (no cross-flow).
    h = 0.5 * otter().model.params.length
    rng = np.random.default_rng(7)
    for kind in ("otter", "cybership2", "telemetron"):
        model = _model(kind)
        fast, slow = _pair(kind)
        for _ in range(500):
            x = model.initial_state(np.zeros(3), 0.2, 1.0)  # type: ignore[attr-defined]
            r = float(rng.normal()) * 0.5
            x[5] = r
            x[4] = float(rng.uniform(-2.0, 2.0)) * abs(h * r)  # sign change when |v| < h|r|
            u = rng.normal(size=2) * 100.0
            assert np.array_equal(fast(0.0, x, u, CALM, 0.05), slow(0.0, x, u, CALM, 0.05))


def test_the_multirotor_saturation_boundary_matches() -> None:
    # Horizontal acceleration commands within rounding of the envelope, where
    # the kernel asks Python's own math.hypot.
    model = _model("multirotor")
    assert isinstance(model, MultirotorModel)
    amax = model.params.a_xy_max
    fast, slow = _pair("multirotor")
    x = model.initial_state(np.zeros(3), 0.0, 2.0)
    rng = np.random.default_rng(3)
    for _ in range(2000):
        ang = float(rng.uniform(0.0, 2.0 * math.pi))
        mag = amax * (1.0 + float(rng.choice([-1e-15, -1e-10, 0.0, 1e-15, 1e-10, 1e-6])))
        u = np.array([mag * math.cos(ang), mag * math.sin(ang), -1.0, 0.3])
        assert np.array_equal(fast(0.0, x, u, CALM, 0.05), slow(0.0, x, u, CALM, 0.05))


@pytest.mark.parametrize("kind", KINDS)
def test_non_finite_states_give_the_same_numbers_or_the_same_exception(kind: str) -> None:
    model = _model(kind)
    fast, slow = _pair(kind)
    base = model.initial_state(np.zeros(3), 0.5, 1.0)  # type: ignore[attr-defined]
    u = np.ones(len(model.input_names))  # type: ignore[attr-defined]
    for i in range(base.size):
        for bad in (math.inf, -math.inf, math.nan, 1e300):
            x = base.copy()
            x[i] = bad
            _agree(fast, slow, 0.0, x, u, CALM, 0.05)


def test_an_underflowing_yaw_rate_raises_as_in_python() -> None:
    # The cross-flow integral's sign-change branch divides by r². On a 200 m hull
    # (h = 100 m), r = 1e-162 rad/s makes r² zero while (v − h r)(v + h r) is not:
    # the Python step raises ZeroDivisionError, and so does the compiled one (it
    # defers to Python).
    base = otter().model.params
    model = USVModel(replace(base, length=200.0))
    fast, slow = stepper(model, native=True), stepper(model, native=False)
    x = model.initial_state(np.zeros(3), 0.0, 1.0)
    x[5] = 1e-162
    x[4] = 0.5 * 100.0 * x[5]
    u = np.array([10.0, 10.0])
    _both_raise(ZeroDivisionError, fast, slow, 0.0, x, u, CALM, 0.05)


def test_arguments_the_kernel_does_not_take_get_python_semantics() -> None:
    # Integer, strided, wrongly sized or (1, 8) arrays, a non-float64 environment,
    # dt as float32 (Python computes in float32 under NumPy 2) or Decimal (Python
    # raises): the kernel declines, and the step is the Python one (the same
    # numbers and dtype, or its error).
    from decimal import Decimal

    model = _model("otter")
    fast, slow = _pair("otter")
    x = model.initial_state(np.zeros(3), 0.4, 1.5)  # type: ignore[attr-defined]
    u = np.array([40.0, 30.0])
    env = Environment(current=np.array([0.1, -0.2, 0.0]), force=np.array([3, 4, 0]))  # int64
    strided = np.empty(16)[::2]
    strided[:] = x
    for args in ((x, u, env), (strided, u, CALM), (x, np.array([40, 30]), CALM)):
        assert np.array_equal(fast(0.0, *args, 0.05), slow(0.0, *args, 0.05))
    a, b = fast(0.0, x, u, CALM, np.float32(0.05)), slow(0.0, x, u, CALM, np.float32(0.05))  # type: ignore[arg-type]
    assert a.dtype == b.dtype and np.array_equal(a, b)
    _both_raise(TypeError, fast, slow, 0.0, x, u, CALM, Decimal("0.05"))
    _both_raise(ValueError, fast, slow, 0.0, x.reshape(1, 8), u, CALM, 0.05)
    _both_raise(ValueError, fast, slow, 0.0, np.zeros(5), u, CALM, 0.05)  # wrong size
    kernel = compiled.native.usv_rk4  # type: ignore[union-attr]
    with pytest.raises(TypeError, match="takes 8 arguments"):
        kernel(x, u)


def test_a_model_that_replaces_its_float_derivative_is_not_stepped_compiled() -> None:
    # A subclass defining derivative and derivative_values but no native_kernel,
    # and an instance given its own derivative_values, keep their Python ẋ.
    class Scaled(USVModel):
        def derivative(self, t, x, u, env):  # type: ignore[no-untyped-def]
            return 0.5 * super().derivative(t, x, u, env)

        def derivative_values(self, t, x, u, env):  # type: ignore[no-untyped-def]
            return tuple(0.5 * v for v in super().derivative_values(t, x, u, env))

    patched = otter().model
    orig = patched.derivative_values
    patched.derivative_values = lambda t, x, u, env: orig(t, x, u, env)  # type: ignore[method-assign]
    for model in (Scaled(otter().model.params), patched):
        step = stepper(model, native=True)
        assert getattr(step, "func", None) is rk4_step_values


def test_native_false_and_the_environment_switch_use_python(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    model = _model("otter")
    assert stepper(model, native=False).func is rk4_step_values  # type: ignore[arg-type, attr-defined]
    monkeypatch.setattr(compiled, "ENABLED", False)  # what FLEXFOLLOW_NATIVE=0 sets at import
    assert stepper(model).func is rk4_step_values  # type: ignore[arg-type, attr-defined]


def test_a_kernel_reads_its_own_copy_of_the_constants() -> None:
    source = np.array([1.0, 2.0])
    kernel = NativeKernel("usv_rk4", source, 8)
    source[0] = 5.0  # the caller's array changes: the kernel's copy does not
    assert kernel.constants.tolist() == [1.0, 2.0]
    assert not kernel.constants.flags.writeable
    with pytest.raises(ValueError):
        kernel.constants[0] = 5.0


def _perturbed(kind: str, rng: np.random.Generator) -> object:
    """The model of ``kind`` with every float parameter scaled by a random factor,
    some by 1e-160 (subnormal squares) or 1e150."""
    model = _model(kind)
    params = model.params  # type: ignore[attr-defined]
    changes = {}
    for name, value in vars(params).items():
        if name.startswith("_") or isinstance(value, bool) or not isinstance(value, float):
            continue
        if (
            not hasattr(type(params), "__dataclass_fields__")
            or not params.__dataclass_fields__[name].init
        ):
            continue
        factor = float(rng.choice([1.0, 0.5, 2.0, 1e-160, 1e150]))
        changes[name] = value * factor
    for _ in range(20):  # a combination the parameter set accepts
        try:
            return type(model)(replace(params, **changes))
        except ValueError:
            changes.popitem()
    return model


@pytest.mark.parametrize("kind", KINDS)
def test_parameter_sets_far_from_the_shipped_ones_match_too(kind: str) -> None:
    # Every model with its parameters scaled at random (tiny limits whose squares
    # are subnormal, huge ones): the kernel reads them, and rounds as Python does.
    rng = np.random.default_rng(1218)
    for _ in range(40):
        model = _perturbed(kind, rng)
        fast, slow = stepper(model, native=True), stepper(model, native=False)  # type: ignore[arg-type]
        for _ in range(50):
            x, u, env = _wide_case(model, rng)
            _agree(fast, slow, 0.0, x, u, env, 0.05)


def test_the_multirotor_envelope_with_a_subnormal_square_limit() -> None:
    # a_xy,max = 3e-162: a² is subnormal and the sum of squares cannot decide the
    # saturation; the kernel asks math.hypot (a review's reproducer).
    base = _model("multirotor")
    model = MultirotorModel(replace(base.params, acc_hor_max=3e-162))  # type: ignore[attr-defined]
    x = model.initial_state(np.zeros(3), 0.0, 0.0)
    u = np.array([2.7034769584808703e-162, 1.5442163894810776e-162, 0.0, 0.0])
    got = stepper(model, native=True)(0.0, x, u, CALM, 0.05)
    assert np.array_equal(got, stepper(model, native=False)(0.0, x, u, CALM, 0.05))


def test_a_simple_marine_vessel_at_rest_and_one_overflowing_flow_term() -> None:
    # simple_marine: us = 0 and −0 (no turn rate at rest); the Otter: only the
    # (v + h r)³ term of the cross-flow integral overflows.
    fast, slow = _pair("simple_marine")
    for us in (0.0, -0.0, 5e-324):
        x = np.array([0.0, 0.0, 0.0, us, 50.0, 30.0])
        u = np.array([50.0, 30.0])
        assert np.array_equal(fast(0.0, x, u, CALM, 0.05), slow(0.0, x, u, CALM, 0.05))
    fast, slow = _pair("otter")
    x = _model("otter").initial_state(np.zeros(3), 0.0, 1.0)  # type: ignore[attr-defined]
    x[4], x[5] = 1e103, 2e103  # w1 = v − h r < 0 < w2 = v + h r, w2³ overflows
    u = np.array([10.0, 10.0])
    _both_raise(OverflowError, fast, slow, 0.0, x, u, CALM, 0.05)


def test_an_output_overlapping_the_inputs_gets_the_right_numbers() -> None:
    model = _model("otter")
    x = model.initial_state(np.zeros(3), 0.4, 1.5)  # type: ignore[attr-defined]
    u = np.array([40.0, 30.0])
    expected = stepper(model, native=False)(0.0, x, u, CALM, 0.05)  # type: ignore[arg-type]
    kernel = model.native_kernel()
    run = compiled.native.usv_rk4  # type: ignore[union-attr]
    for shift in (0, 1):
        buf = np.zeros(9)
        buf[:8] = x
        assert run(kernel.constants, buf[:8], u, CALM.current, CALM.wind, CALM.force, 0.05,
                   buf[shift:shift + 8])  # fmt: skip
        assert np.array_equal(buf[shift : shift + 8], expected)


def test_a_replaced_parameter_set_reaches_the_kernel() -> None:
    # model.params replaced after the step was made: the Python step reads it at
    # every call, and so does the compiled one.
    model = otter().model
    fast, slow = stepper(model, native=True), stepper(model, native=False)
    x = model.initial_state(np.zeros(3), 0.0, 1.0)
    u = np.array([80.0, 80.0])
    before = fast(0.0, x, u, CALM, 0.1)
    model.params = replace(model.params, m11=3.0 * model.params.m11)
    after = fast(0.0, x, u, CALM, 0.1)
    assert np.array_equal(after, slow(0.0, x, u, CALM, 0.1))
    assert not np.array_equal(after, before)


def test_a_build_of_another_interface_or_constant_count_is_not_used(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import importlib
    import types

    stale = types.SimpleNamespace(ABI=compiled.ABI - 1)
    monkeypatch.setattr(importlib, "import_module", lambda name: stale)
    module, status = compiled._load()
    assert module is None and "interface" in status
    monkeypatch.undo()

    class Short(USVModel):
        def native_kernel(self) -> NativeKernel:
            return NativeKernel("usv_rk4", np.zeros(3), 8)

        derivative = USVModel.derivative
        derivative_values = USVModel.derivative_values

    with pytest.raises(ValueError, match="3 constants"):
        stepper(Short(otter().model.params), native=True)


@pytest.mark.parametrize(("value", "on"), [("0", False), ("off", False), (" False ", False),
                                           ("no", False), ("1", True), ("", True)])  # fmt: skip
def test_the_environment_switch(value: str, on: bool) -> None:
    import subprocess
    import sys

    env = {**os.environ, "FLEXFOLLOW_NATIVE": value}
    out = subprocess.run(
        [sys.executable, "-c", "from flexfollow import compiled; print(compiled.ENABLED)"],
        capture_output=True, text=True, env=env, check=True,
    )  # fmt: skip
    assert out.stdout.strip() == str(on)


def test_changed_parameters_reach_the_kernel() -> None:
    # The constants come from the model's own parameter set (a heavier Otter
    # accelerates less), not from a default.
    light = otter().model
    heavy = USVModel(replace(light.params, m11=2.0 * light.params.m11))
    x = light.initial_state(np.zeros(3), 0.0, 1.0)
    u = np.array([80.0, 80.0])
    a = stepper(light, native=True)(0.0, x, u, CALM, 0.1)
    b = stepper(heavy, native=True)(0.0, x, u, CALM, 0.1)
    assert b[3] - x[3] < a[3] - x[3]
    assert np.array_equal(b, stepper(heavy, native=False)(0.0, x, u, CALM, 0.1))


@pytest.mark.parametrize(
    "scenario", ["towing_pair.toml", "fig7_uav_avoidance.toml", "usv_over_auv.toml"]
)
def test_a_world_run_is_the_same_compiled_or_not(
    scenario: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Whole runs (tow forces, currents, wind; the Otter, the multirotor, the AUV
    # between them): every recorded array the same to the last bit.
    from flexfollow import cli
    from flexfollow.scenario import build_world, loads

    def run() -> list[np.ndarray]:
        sc = loads(cli.shipped_scenarios()[scenario].read_text())
        sc = sc.variant(sc.variant_names()[0])
        result = build_world(sc).run(min(60.0, sc.scenario.duration_s))
        arrays = [result.time]
        for track in result.tracks:
            arrays += [v for v in vars(track).values() if isinstance(v, np.ndarray)]
        for tow in result.tows:
            arrays += [v for v in vars(tow).values() if isinstance(v, np.ndarray)]
        return arrays

    fast = run()
    monkeypatch.setattr(compiled, "ENABLED", False)  # the steps and the autopilots
    python = run()
    assert len(fast) == len(python) >= 10
    for a, b in zip(fast, python, strict=True):
        assert np.array_equal(a, b, equal_nan=True)


# -- the USV autopilot (USVAutopilot.command) ------------------------------------

USV_KINDS = ("otter", "cybership2", "telemetron")


def _autopilot_state(ap: USVAutopilot) -> tuple[object, ...]:
    ref = ap._ref
    return (ap._started, ap._u_ref, ap._z_u, ap._z_r, ap._psi_target, ap._beta,
            ref.psi, ref.rate, ref.accel)  # fmt: skip


def _autopilot_pair(kind: str) -> tuple[USVAutopilot, USVAutopilot]:
    fast = VEHICLES[kind].factory(0.0).make_autopilot()
    assert isinstance(fast, USVAutopilot) and fast._kernel is not None
    slow = USVAutopilot(fast.params, fast.gains, native=False)
    assert slow._kernel is None
    return fast, slow


@pytest.mark.parametrize("kind", USV_KINDS)
def test_the_compiled_usv_autopilot_gives_the_python_commands_and_states(kind: str) -> None:
    # Seeded random sequences: states and set-points anywhere, steps from 0 to 20 s
    # (the heading reference's sub-steps), resets, set-points below the stop speed
    # and without a course; the commands and every state variable stay identical.
    fast, slow = _autopilot_pair(kind)
    rng = np.random.default_rng(20261218)
    for i in range(4000):
        if rng.random() < 0.01:
            fast.reset()
            slow.reset()
        state = VehicleState(
            rng.normal(size=3) * 100.0 * np.array([1.0, 1.0, 0.0]),
            rng.normal(size=3) * float(rng.choice([0.05, 2.0, 8.0])) * np.array([1.0, 1.0, 0.0]),
            float(rng.uniform(-10.0, 10.0)),
            float(rng.normal()) * 0.3,
        )
        nu = rng.normal(size=3) * float(rng.choice([0.01, 1.0, 5.0, 50.0])) * np.array([1, 1, 0])
        sp = Command.from_velocity(0.0, nu, fallback_course=float(rng.uniform(0.0, 6.0)))
        if rng.random() < 0.05:
            sp = replace(sp, speed=math.nan)
        if rng.random() < 0.05:
            sp = replace(sp, course=math.inf)
        dt = float(rng.choice([0.0, 0.01, 0.05, 0.1, 1.0, 20.0]))
        a = fast.command(0.0, dt, state, sp)
        b = slow.command(0.0, dt, state, sp)
        assert a.dtype == np.float64 and np.array_equal(a, b), (kind, i)
        assert _autopilot_state(fast) == _autopilot_state(slow), (kind, i)


def test_the_usv_autopilot_defers_where_python_raises_or_gets_no_floats() -> None:
    fast, slow = _autopilot_pair("otter")
    sp = Command.from_velocity(0.0, np.array([1.0, 0.5, 0.0]))
    ok = VehicleState(np.zeros(3), np.array([1.0, 0.2, 0.0]), 0.3, 0.01)
    fast.command(0.0, 0.05, ok, sp)
    slow.command(0.0, 0.05, ok, sp)
    # a huge step: the reference's sub-step loop is Python's (the same numbers)
    state = VehicleState(np.zeros(3), np.array([1.0, 0.2, 0.0]), 0.3, 0.01)
    assert np.array_equal(fast.command(0.0, 1e6, state, sp), slow.command(0.0, 1e6, state, sp))
    assert _autopilot_state(fast) == _autopilot_state(slow)
    # an unchecked state beyond the physical range: Python's own exception, or numbers
    huge = VehicleState.unchecked(np.zeros(3), np.array([1e308, 1e308, 0.0]), 1e308, 0.0)
    _agree(fast.command, slow.command, 0.0, 0.05, huge, sp)
    with pytest.raises(TypeError, match="takes 10 arguments"):
        fast._kernel()  # type: ignore[misc]


def test_a_subclass_or_replaced_gains_keep_the_python_numbers() -> None:
    class Tweaked(USVAutopilot):
        def _crab(self, vn: float, ve: float, sog: float, psi: float) -> float:
            return 0.0

    base, _ = _autopilot_pair("otter")
    assert Tweaked(base.params, base.gains)._kernel is None
    # gains replaced after construction: the kernel reads the new ones, as Python does
    fast, slow = _autopilot_pair("otter")
    unchanged, _ = _autopilot_pair("otter")
    state = VehicleState(np.zeros(3), np.array([0.5, 0.0, 0.0]), 0.0, 0.0)
    sp = Command.from_velocity(0.0, np.array([0.0, 3.0, 0.0]))
    for ap in (fast, slow, unchanged):  # the kernel's constants are made by now
        ap.command(0.0, 0.1, state, sp)
    for ap in (fast, slow):
        ap.gains = replace(ap.gains, accel_max=0.05, yaw_rate_max=0.1)
    differed = 0
    for _ in range(50):
        a = fast.command(0.0, 0.1, state, sp)
        assert np.array_equal(a, slow.command(0.0, 0.1, state, sp))
        differed += not np.array_equal(a, unchanged.command(0.0, 0.1, state, sp))
    assert _autopilot_state(fast) == _autopilot_state(slow)
    assert differed > 0  # the new gains took effect (a stale copy would not)
    assert fast._u_ref < unchanged._u_ref  # the lower acceleration limit


def test_the_usv_autopilot_state_of_another_kind_gets_python_semantics() -> None:
    # State attributes that are not floats: read only where the Python method reads
    # them (a not-started autopilot overwrites them first), and where it does, its
    # own exception with its own partial writes (a review's reproducers).
    from decimal import Decimal

    state = VehicleState(np.zeros(3), np.array([1.0, 0.2, 0.0]), 0.3, 0.01)
    sp = Command.from_velocity(0.0, np.array([1.0, 0.5, 0.0]))
    fast, slow = _autopilot_pair("otter")
    for ap in (fast, slow):
        ap._beta = None  # type: ignore[assignment]
        ap.reset()
    assert np.array_equal(fast.command(0.0, 0.05, state, sp), slow.command(0.0, 0.05, state, sp))
    assert _autopilot_state(fast) == _autopilot_state(slow)
    for bad in (None, Decimal("0.1")):
        fast, slow = _autopilot_pair("otter")
        for ap in (fast, slow):
            ap.command(0.0, 0.05, state, sp)
            ap._z_u = bad  # type: ignore[assignment]
        _both_raise(TypeError, fast.command, slow.command, 0.0, 0.05, state, sp)
        assert _autopilot_state(fast) == _autopilot_state(slow)
    # a numpy float heading: Python's arithmetic on it (the kernel declines)
    fast, slow = _autopilot_pair("otter")
    state64 = VehicleState.unchecked(state.position, state.velocity, np.float64(0.3), 0.01)
    for _ in range(3):
        assert np.array_equal(
            fast.command(0.0, 0.05, state64, sp), slow.command(0.0, 0.05, state64, sp)
        )
    assert _autopilot_state(fast) == _autopilot_state(slow)


def test_the_usv_autopilot_reads_its_reference_model_as_it_is_now() -> None:
    # The reference model's limits changed after the first call, or the model
    # replaced by a subclass with its own step: the numbers stay Python's.
    from flexfollow.vehicles.reference import HeadingReference

    state = VehicleState(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0, 0.0)
    sp = Command.from_velocity(0.0, np.array([0.0, 1.5, 0.0]))
    fast, slow = _autopilot_pair("otter")
    for ap in (fast, slow):
        ap.command(0.0, 0.1, state, sp)
        ap._ref.accel_max = 0.01
        ap._ref.omega = 3.0 * ap._ref.omega
    for _ in range(20):
        assert np.array_equal(fast.command(0.0, 0.1, state, sp), slow.command(0.0, 0.1, state, sp))
    assert _autopilot_state(fast) == _autopilot_state(slow)
    assert abs(fast._ref.accel) <= 0.01

    class Frozen(HeadingReference):
        def step(self, target: float, h: float, rate_max: float) -> None:
            return None  # never moves

    fast, slow = _autopilot_pair("otter")
    for ap in (fast, slow):
        ap._ref = Frozen(1.0)
    for _ in range(5):
        assert np.array_equal(fast.command(0.0, 0.1, state, sp), slow.command(0.0, 0.1, state, sp))
    assert fast._ref.psi == 0.0 and _autopilot_state(fast) == _autopilot_state(slow)
