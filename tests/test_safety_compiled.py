"""The safety layer's compiled steps in flexfollow/_native.c give the Python code's
numbers, or decline and the Python runs: the turn-rate check (``turn_margin``,
SafetyFilter._margin_one) and the own-state prediction (``own_prediction``,
SafetyLayer.predict)."""

from __future__ import annotations

import importlib
import math
import os

import numpy as np
import pytest

from flexfollow import compiled
from flexfollow.bench.runner import Spec, _factory, run_spec
from flexfollow.bench.situations import Situation, VehicleKind, build_case
from flexfollow.parameters import Limits

safety = importlib.import_module("flexfollow.safety")
SafetyConfig, SafetyFilter, SafetyLayer = (
    safety.SafetyConfig,
    safety.SafetyFilter,
    safety.SafetyLayer,
)

BUILT = compiled.native is not None
if os.environ.get("FLEXFOLLOW_REQUIRE_NATIVE") == "1" and not BUILT:  # .ci/run sets it
    raise RuntimeError("flexfollow._native was not built: the install found no C compiler")
pytestmark = pytest.mark.skipif(not BUILT, reason="flexfollow._native not built (no C compiler)")


def _bits(a: np.ndarray) -> bytes:
    """The array's bytes: equal only for the same numbers, signs of zero included."""
    return np.ascontiguousarray(a, dtype=np.float64).tobytes()


def _same(a: float, b: float) -> bool:
    """The same number (NaN alike; −0.0 = 0.0, which the check only compares with 0)."""
    return a == b or (math.isnan(a) and math.isnan(b))


def _config(rng: np.random.Generator) -> SafetyConfig:
    kind = rng.integers(0, 3)
    rate = None if kind == 1 else float(rng.uniform(0.02, 1.5))
    radius = None if kind == 0 else float(rng.uniform(1.0, 60.0))
    return SafetyConfig(
        radius=float(rng.uniform(1.0, 20.0)),
        margin=float(rng.uniform(0.0, 3.0)),
        delay=float(rng.choice([0.0, rng.uniform(0.0, 2.0)])),
        # 0 (a step response), typical, and so slow that the hold keeps no sample
        time_constant=float(rng.choice([0.0, rng.uniform(0.1, 20.0), 300.0])),
        u_min=float(rng.choice([0.0, rng.uniform(0.0, 1.0)])),
        turn_rate=rate,
        turn_radius=radius,
        turn_delay=float(rng.choice([0.0, rng.uniform(0.0, 3.0)])),
    )


def _inputs(rng: np.random.Generator, config: SafetyConfig, u_max: float) -> tuple:
    m = int(rng.integers(1, 5))
    own = rng.uniform(-80.0, 80.0, 3)
    # obstacles far and near: near ones keep the last bits of the hold's displacement
    # (a position of 80 m would round them away)
    obs = own - rng.uniform(-1.0, 1.0, (m, 3)) * 10.0 ** rng.uniform(-2.0, 2.0, (m, 1))
    vel = rng.uniform(-3.0, 3.0, (m, 3))
    p0 = (own - obs)[:, :2]  # a strided (M, 2) view, as _turning makes it
    vo = vel[:, :2]
    reach = config.radius + config.margin
    h_now = np.sqrt(np.einsum("md,md->m", p0, p0)) - reach
    near = int(np.argmin(h_now))
    speed = float(rng.choice([0.0, 1e-12, rng.uniform(0.0, u_max)]))
    course = rng.uniform(-math.pi, math.pi)
    out = np.array([speed * math.cos(course), speed * math.sin(course), rng.uniform(-0.5, 0.5)])
    chi0 = float(rng.uniform(-math.pi, math.pi))
    s0 = float(rng.uniform(0.0, u_max))
    u_b = float(rng.choice([config.u_min, u_max, rng.uniform(0.0, u_max)]))
    return out, chi0, s0, p0, vo, h_now, near, reach, u_b


def test_the_turn_check_is_compiled_here() -> None:
    """On this machine numpy's sin, cos, arctan2, hypot and exp are the C library's,
    so the compiled check is used (CI runs where it is)."""
    f = SafetyFilter(SafetyConfig(radius=5.0, turn_rate=0.3), Limits(2.0))
    assert f._turn_margin is not None
    limited = SafetyConfig(radius=5.0, turn_rate=0.3)
    assert SafetyFilter(limited, Limits(2.0), native=False)._turn_margin is None
    assert SafetyFilter(SafetyConfig(radius=5.0), Limits(2.0))._turn_margin is None  # no check


@pytest.mark.parametrize("seed", range(6))
def test_seeded_margins_are_the_python_check_s_numbers(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    ran = total = 0
    for _ in range(1000):
        config = _config(rng)
        u_max = float(rng.uniform(0.5, 4.0))
        compiled_f = SafetyFilter(config, Limits(u_max), native=True)
        python_f = SafetyFilter(config, Limits(u_max), native=False)
        assert compiled_f._turn_margin is not None and python_f._turn_margin is None
        args = _inputs(rng, config, u_max)
        want = python_f._margin_one(*args)
        got = compiled_f._margin_one(*args)
        assert _same(got, want), (config, args, got, want)
        out, chi0, s0, p0, vo, h_now, near, reach, u_b = args
        direct = compiled_f._turn_margin(
            *out[:2].tolist(), chi0, s0, config.turn_rate, config.turn_radius,
            config.time_constant, config.turn_delay, SafetyFilter.HOLD, safety._N_GRID,
            p0, vo, h_now, near, reach, u_b, config.rate_at(u_b),
        )  # fmt: skip
        total += 1
        ran += direct is not None
        if direct is not None:
            assert _same(direct, want)
    assert ran == total  # finite inputs: the kernel decided every one itself


def test_the_kernel_declines_where_python_must_decide() -> None:
    """Not finite (numpy would warn, and warnings may be errors), another type, a
    division by zero: None, and the filter's answer is the Python one."""
    rng = np.random.default_rng(7)
    config = SafetyConfig(radius=5.0, turn_rate=0.4, time_constant=2.0, turn_delay=0.5)
    f = SafetyFilter(config, Limits(2.0), native=True)
    py = SafetyFilter(config, Limits(2.0), native=False)
    out, chi0, s0, p0, vo, h_now, near, reach, u_b = _inputs(rng, config, 2.0)
    kern = f._turn_margin

    def call(**change: object) -> object:
        a = {"cx": float(out[0]), "cy": float(out[1]), "chi0": chi0, "s0": s0,
             "rate": config.turn_rate, "radius": config.turn_radius,
             "tau": config.time_constant, "t_d": config.turn_delay, "hold": SafetyFilter.HOLD,
             "n": safety._N_GRID, "p0": p0, "vo": vo, "h": h_now, "near": near,
             "reach": reach, "u_b": u_b, "w_b": config.rate_at(u_b)}  # fmt: skip
        a.update(change)
        return kern(*a.values())

    assert call() is not None
    for bad in (
        {"cx": math.inf}, {"s0": math.nan}, {"reach": math.inf}, {"cx": 1},
        {"u_b": np.float64(1.0)},
        {"rate": 1}, {"radius": 0.0}, {"w_b": 0.0}, {"n": 0}, {"n": 10_000}, {"near": 99},
        {"near": -1}, {"near": 1.0}, {"p0": p0.astype(np.float32)}, {"p0": p0[:, :1]},
        {"h": h_now[:0]}, {"h": np.full_like(h_now, math.nan)}, {"p0": np.full_like(p0, math.inf)},
    ):  # fmt: skip
        assert call(**bad) is None, bad
    for arrays in (
        (np.full_like(p0, math.inf), vo, h_now),
        (p0, vo, np.full_like(h_now, math.nan)),
    ):
        with np.errstate(all="ignore"):
            args = (out, chi0, s0, *arrays[:2], arrays[2], near, reach, u_b)
            assert _same(f._margin_one(*args), py._margin_one(*args))
    with pytest.raises(TypeError, match="17 arguments"):
        kern(1.0)


def test_the_kernel_is_not_used_where_numpy_s_trigonometry_differs(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A numpy with SIMD sin/cos of its own (AVX-512) would make the compiled check
    differ from the Python one in the last bit: then it is not used."""
    monkeypatch.setattr(safety, "_TRIG_MATCHES", None)
    monkeypatch.setattr(safety, "_numpy_trig_is_the_c_library_s", lambda: False)
    f = SafetyFilter(SafetyConfig(radius=5.0, turn_rate=0.3), Limits(2.0), native=True)
    assert f._turn_margin is None
    monkeypatch.setattr(safety, "_TRIG_MATCHES", None)
    monkeypatch.undo()
    assert safety._numpy_trig_is_the_c_library_s()


@pytest.mark.parametrize(
    ("label", "situation"),
    [("flexfollow", Situation.SUSTAINED_TURN), ("constant_bearing+safe", Situation.SHARP_TURN)],
)
def test_whole_auv_runs_record_the_same_numbers(
    label: str, situation: Situation, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A benchmark case of the AUV (turn-limited, the check runs every step) with the
    compiled check and without it: every recorded series equal, bit for bit."""
    name, _, wrapper = label.partition("+")
    spec = Spec(name, (), situation, VehicleKind("remus100"), 3, True, label, wrapper)
    results = {}
    for on in (True, False):  # every kernel on, then every one off
        monkeypatch.setattr(safety, "_TRIG_MATCHES", on)
        monkeypatch.setattr(compiled, "ENABLED", on)
        case = build_case(situation, VehicleKind("remus100"), _factory(spec), 3, quick=True)
        results[on] = case.world.run(case.duration)
        assert run_spec(spec).error is None
    a, b = results[True]["follower"], results[False]["follower"]
    for field in ("position", "velocity", "heading", "command", "state", "actuator"):
        assert np.array_equal(getattr(a, field), getattr(b, field), equal_nan=True), field


def _history(rng: np.random.Generator, t: float, delay: float) -> list[tuple[float, tuple]]:
    """Set-points sent before ``t``: a few control periods apart, reaching back past
    the delay (the oldest acts from before the window) or not (the velocity held),
    speeds from 0 to beyond u_max, some with a vertical rate, repeated stamps."""
    n = int(rng.integers(0, 14))
    period = float(rng.choice([0.05, 0.1, rng.uniform(0.01, 1.5)]))
    first = t - float(rng.uniform(0.0, delay + 2.0 * period)) - period * (n - 1)
    stamps = first + period * np.arange(n)
    stamps[rng.uniform(size=n) < 0.1] -= period  # a repeated or out-of-step stamp
    out = []
    for tj in np.minimum(stamps, t).tolist():
        speed = float(rng.choice([0.0, 1e-10, rng.uniform(0.0, 4.0)]))
        course = float(rng.uniform(-math.pi, math.pi))
        nu = (speed * math.cos(course), speed * math.sin(course), float(rng.uniform(-1.0, 1.0)))
        out.append((tj, nu))
    return out


@pytest.mark.parametrize("seed", range(4))
def test_seeded_predictions_are_the_python_layer_s_numbers(seed: int) -> None:
    """SafetyLayer.predict compiled and in Python: the same six numbers on 1500
    seeded configurations (turn-limited or not, lag or step), histories and states,
    each decided by the kernel itself."""
    rng = np.random.default_rng(400 + seed)
    decided = 0
    for _ in range(1500):
        config = _config(rng)
        if config.delay <= 0.0 or rng.uniform() < 0.3:  # a delay: else predict is a copy
            config = SafetyConfig(**{**config.__dict__, "delay": float(rng.uniform(0.05, 3.0))})
        if rng.uniform() < 0.25:  # no turn limit: the lag alone
            config = SafetyConfig(**{**config.__dict__, "turn_rate": None, "turn_radius": None})
        limits = Limits(float(rng.uniform(0.5, 4.0)))
        fast = SafetyLayer(config, limits, native=True)
        slow = SafetyLayer(config, limits, native=False)
        assert fast._predict_kernel is not None and slow._predict_kernel is None
        t = float(rng.uniform(0.0, 500.0))
        sent = _history(rng, t, config.delay)
        fast._sent.extend(sent)
        slow._sent.extend(sent)
        position = rng.uniform(-200.0, 200.0, 3)
        velocity = rng.uniform(-3.0, 3.0, 3) * float(rng.choice([0.0, 1e-12, 1.0]))
        direct = fast._predict_kernel(
            fast._sent, t, config.delay, config.time_constant, config.u_min,
            config.turn_rate, config.turn_radius, *position.tolist(), *velocity.tolist(),
        )  # fmt: skip
        decided += direct is not None
        (rf, vf), (rs, vs) = (
            fast.predict(t, position, velocity),
            slow.predict(t, position, velocity),
        )
        assert _bits(rf) == _bits(rs) and _bits(vf) == _bits(vs)
    assert decided == 1500


def test_the_prediction_kernel_declines_where_python_must_decide() -> None:
    """None (the Python runs) for another type, a value not finite, no delay, a
    sub-step count beyond the kernel's, a zero turn radius; the Python's numbers
    (or its exception) either way."""
    config = SafetyConfig(radius=5.0, delay=1.0, time_constant=2.0, turn_rate=0.3)
    layer = SafetyLayer(config, Limits(2.0), native=True)
    kern = layer._predict_kernel
    assert kern is not None
    state = (1.0, 2.0, 0.0, 1.5, 0.2, 0.0)
    good = [(9.5, (1.0, 0.5, 0.0)), (9.9, (1.2, 0.4, 0.0))]
    args = (10.0, 1.0, 2.0, 0.0, 0.3, None)
    assert kern(good, *args, *state) is not None
    assert kern(tuple(good), *args, *state) is not None  # any sequence
    for sent in (
        [(9.5, (1, 0.5, 0.0))],  # an int
        [(np.float64(9.5), (1.0, 0.5, 0.0))],  # a numpy scalar
        [(9.5, [1.0, 0.5, 0.0])],  # a list, not a tuple
        [(9.5, (math.nan, 0.5, 0.0))],  # not finite: the result is not
        3,  # not a sequence
    ):
        assert kern(sent, *args, *state) is None
    assert kern(good, 10.0, 0.0, 2.0, 0.0, 0.3, None, *state) is None  # no delay
    long_ago = [(-1e6, (1.0, 0.5, 0.0)), (9.9, (1.2, 0.4, 0.0))]  # acting for 1e6 s
    assert kern(long_ago, 10.0, 2e6, 2.0, 0.0, 0.3, None, *state) is None  # 1e7 sub-steps
    assert kern(good, 10.0, 1.0, 2.0, 0.0, None, 0.0, *state) is None  # radius 0: Python raises
    assert kern(good, 10.0, 1.0, 2.0, 0.0, 0.3, None, math.inf, *state[1:]) is None
    assert kern(good, 10.0, 1.0, 2.0, 0.0, 0.3, None, 1, *state[1:]) is None
    with pytest.raises(TypeError, match="13 arguments"):
        kern(good)
    # where it declines, predict is the Python's: here NaN in, NaN out
    layer._sent.extend([(9.5, (math.nan, 0.5, 0.0))])
    python = SafetyLayer(config, Limits(2.0), native=False)
    python._sent.extend(layer._sent)
    pos, vel = np.array(state[:3]), np.array(state[3:])
    got, ref = layer.predict(10.0, pos, vel), python.predict(10.0, pos, vel)
    assert np.array_equal(got[0], ref[0], equal_nan=True)
    assert np.array_equal(got[1], ref[1], equal_nan=True)


@pytest.mark.parametrize("seed", range(4))
def test_seeded_filters_with_the_compiled_first_test_are_the_python_s(seed: int) -> None:
    """SafetyFilter.filter with the compiled first test of the turn-rate check
    (``turn_recoverable``: _turning's set-up and margin_one twice) and all in
    Python: the same set-point, action and counters on 1000 seeded cases each
    (obstacles near and far, one to four, own state predicted or not), the kernel
    deciding every one, both ways (recoverable or not) many times."""
    rng = np.random.default_rng(500 + seed)
    answers = {True: 0, False: 0}
    for _ in range(1000):
        config = _config(rng)
        if not config.turn_limited:
            config = SafetyConfig(**{**config.__dict__, "turn_rate": 0.2})
        u_max = float(rng.uniform(0.5, 4.0))
        fast = SafetyFilter(config, Limits(u_max), planar=bool(rng.integers(0, 2)), native=True)
        slow = SafetyFilter(config, Limits(u_max), planar=fast.planar, native=False)
        assert fast._turn_recoverable is not None and slow._turn_recoverable is None
        m = int(rng.integers(1, 5))
        own = rng.uniform(-80.0, 80.0, 3)
        obs = own - rng.uniform(-1.0, 1.0, (m, 3)) * 10.0 ** rng.uniform(0.0, 2.0, (m, 1))
        vel = rng.uniform(-3.0, 3.0, (m, 3))
        v = rng.uniform(-1.0, 1.0, 3) * u_max
        course = rng.uniform(-math.pi, math.pi)
        speed = float(rng.uniform(0.0, u_max))
        nu = np.array([speed * math.cos(course), speed * math.sin(course), 0.0])
        predicted = None
        if rng.uniform() < 0.5:
            predicted = (own + rng.uniform(-2.0, 2.0, 3), v + rng.uniform(-0.3, 0.3, 3))
        r_hat, v_hat = (own + v * config.delay, v) if predicted is None else predicted
        u_top = math.sqrt(max(u_max**2 - nu[2] * nu[2], 0.0))
        direct = fast._turn_recoverable(
            *nu[:2].tolist(), *r_hat[:2].tolist(), *v_hat[:2].tolist(), obs, vel,
            config.delay, config.radius + config.margin, u_top, config.u_min,
            config.turn_rate, config.turn_radius, config.time_constant, config.turn_delay,
            SafetyFilter.HOLD, safety._N_GRID, float(r_hat[2]),
        )  # fmt: skip
        assert direct is not None
        answers[direct >= 0.0] += 1
        # the margin that decides, bit for bit: margin_one(u_top), else margin_one(u_min)
        p0 = (r_hat - (obs + vel * config.delay))[:, :2]
        h_now = np.sqrt(np.einsum("md,md->m", p0, p0)) - (config.radius + config.margin)
        s0 = math.hypot(float(v_hat[0]), float(v_hat[1]))
        chi0 = math.atan2(v_hat[1], v_hat[0]) if s0 > 1e-6 else math.atan2(nu[1], nu[0])
        one = (nu, chi0, s0, p0, vel[:, :2], h_now, int(np.argmin(h_now)),
               config.radius + config.margin)  # fmt: skip
        expected = slow._margin_one(*one, u_top)
        if not expected >= 0.0:
            expected = slow._margin_one(*one, config.u_min)
        assert direct == expected
        a = fast.filter(own, v, nu, obs, vel, predicted=predicted)
        b = slow.filter(own, v, nu, obs, vel, predicted=predicted)
        assert _bits(a[0]) == _bits(b[0]) and a[1] is b[1]
        assert (fast.filtered, fast.infeasible) == (slow.filtered, slow.infeasible)
    assert min(answers.values()) > 100, answers


def test_the_first_test_kernel_declines_and_is_gated() -> None:
    """None for another type or a value not finite (the Python decides); not used
    where numpy's einsum is not the products' sum (a fused multiply-add)."""
    config = SafetyConfig(radius=5.0, turn_rate=0.3, delay=0.5)
    f = SafetyFilter(config, Limits(2.0), native=True)
    kern = f._turn_recoverable
    assert kern is not None
    obs, vel = np.array([[10.0, 0.0, 0.0]]), np.zeros((1, 3))
    args = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, obs, vel, 0.5, 5.0, 2.0, 0.0, 0.3, None, 0.0, 0.0,
            1.0, 120, 0.0]  # fmt: skip
    assert isinstance(kern(*args), float)
    for i, bad in ((0, 1), (0, math.nan), (2, math.inf), (6, obs.astype(np.float32)),
                   (6, obs[:, :2]), (7, np.zeros((2, 3))), (12, 1), (17, 120.0),
                   (7, np.array([[math.nan, 0.0, 0.0]])),
                   (7, np.array([[0.0, 0.0, math.inf]])),  # the vertical column too
                   (18, math.nan)):  # fmt: skip
        assert kern(*args[:i], bad, *args[i + 1 :]) is None, (i, bad)
    assert kern(*args[:13], 0.0, *args[14:]) is None  # a zero turn radius: Python raises
    with pytest.raises(TypeError, match="19 arguments"):
        kern(1.0)
    assert safety._numpy_einsum_is_the_products_sum()


def test_the_first_test_is_not_used_where_einsum_differs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(safety, "_EINSUM_MATCHES", None)
    monkeypatch.setattr(safety, "_numpy_einsum_is_the_products_sum", lambda: False)
    f = SafetyFilter(SafetyConfig(radius=5.0, turn_rate=0.3), Limits(2.0), native=True)
    assert f._turn_recoverable is None and f._turn_margin is not None


def test_the_first_test_turns_away_from_the_first_of_equally_near_obstacles() -> None:
    """Two obstacles exactly as near (mirror images) moving differently: the backup
    turns away from the first, as np.argmin picks it; the margin is the Python's."""
    config = SafetyConfig(radius=5.0, turn_rate=0.3, delay=0.5, time_constant=1.0)
    fast = SafetyFilter(config, Limits(2.0), native=True)
    slow = SafetyFilter(config, Limits(2.0), native=False)
    kern = fast._turn_recoverable
    assert kern is not None
    # at t + τ_d (0.5 s) the two are at (12, ±7): as near as each other
    for obs, vel in (
        (np.array([[12.0, 7.75, 0.0], [11.85, -7.0, 0.0]]), [[0.0, -1.5, 0.0], [0.3, 0.0, 0.0]]),
        (np.array([[11.85, -7.0, 0.0], [12.0, 7.75, 0.0]]), [[0.3, 0.0, 0.0], [0.0, -1.5, 0.0]]),
    ):
        vel = np.array(vel)
        nu = np.array([1.5, 0.0, 0.0])
        p0 = (np.zeros(3) - (obs + vel * 0.5))[:, :2]
        h_now = np.sqrt(np.einsum("md,md->m", p0, p0)) - 5.0
        assert h_now[0] == h_now[1]
        args = (nu, 0.0, 1.5, p0, vel[:, :2], h_now, int(np.argmin(h_now)), 5.0)
        expected = slow._margin_one(*args, 2.0)
        if not expected >= 0.0:
            expected = slow._margin_one(*args, 0.0)
        # the other choice of the nearest obstacle gives another margin here
        other = slow._margin_one(*args[:6], 1 - int(np.argmin(h_now)), 5.0, 2.0)
        assert other != slow._margin_one(*args, 2.0)
        got = kern(1.5, 0.0, 0.0, 0.0, 1.5, 0.0, obs, vel, 0.5, 5.0, 2.0, 0.0, 0.3, None,
                   1.0, 0.0, 1.0, safety._N_GRID, 0.0)  # fmt: skip
        assert got == expected


def _layers(**kw: object) -> tuple:
    values: dict = {"radius": 5.0, "delay": 1.0, "time_constant": 2.0, "turn_rate": 0.3, **kw}
    config = SafetyConfig(**values)
    return SafetyLayer(config, Limits(2.0), native=True), SafetyLayer(
        config, Limits(2.0), native=False
    )


def _outcome(call: object) -> object:
    """What ``call()`` gives: its arrays' bytes, or the exception's type and text."""
    try:
        got = call()  # type: ignore[operator]
    except Exception as exc:  # compared, not handled
        return type(exc), str(exc)
    if isinstance(got, tuple):
        return tuple(_bits(g) if isinstance(g, np.ndarray) else g for g in got)
    return got


def test_malformed_states_fail_as_in_python() -> None:
    """A position or velocity of the wrong shape: the Python's exception, compiled or
    not (the floats are taken before the kernel is called)."""
    fast, slow = _layers()
    for layer in (fast, slow):
        layer._sent.extend([(9.5, (1.0, 0.5, 0.0)), (9.9, (1.2, 0.4, 0.0))])
    for pos, vel in (
        (np.array([1.0, 2.0]), np.array([1.5, 0.2, 0.0, 0.7])),
        (np.zeros(4), np.zeros(3)),
        (np.zeros((1, 3)), np.zeros(3)),
    ):
        a = _outcome(lambda: fast.predict(10.0, pos, vel))  # noqa: B023 - called at once
        assert a == _outcome(lambda: slow.predict(10.0, pos, vel))  # noqa: B023
        assert isinstance(a, tuple) and a[0] is ValueError


def test_a_broadcasting_prediction_is_the_python_s() -> None:
    """A (1, 3) predicted position broadcasts in the Python's arithmetic: the compiled
    first test is not asked (it takes (3,) arrays), the filter gives the Python's."""
    config = SafetyConfig(radius=5.0, turn_rate=0.3, u_min=0.5, delay=0.5)
    fast = SafetyFilter(config, Limits(2.0), native=True)
    slow = SafetyFilter(config, Limits(2.0), native=False)
    args = (np.zeros(3), np.array([1.0, 0, 0]), np.array([0.2, 0, 0]),
            np.array([[50.0, 30.0, 0.0]]), np.zeros((1, 3)))  # fmt: skip
    predicted = (np.zeros((1, 3)), np.array([1.0, 0, 0]))
    a = _outcome(lambda: fast.filter(*args, predicted=predicted))
    assert a == _outcome(lambda: slow.filter(*args, predicted=predicted))
    assert not (isinstance(a, tuple) and isinstance(a[0], type))  # a result, no error


@pytest.mark.parametrize("case", ["subnormal time constant", "huge turn rate"])
def test_where_numpy_warns_the_kernels_decline(case: str) -> None:
    """An overflow numpy warns of but that leaves finite numbers in C (-x/τ for a
    subnormal τ before exp; ω·t before the minimum with |Δχ|): the kernels decline,
    so with warnings as errors the filter raises as the Python does, and otherwise
    gives its numbers."""
    import warnings

    values: dict = {"radius": 5.0, "delay": 0.5, "turn_rate": 0.3}
    values.update({"time_constant": 1e-310} if case.startswith("sub") else {"turn_rate": 1e308})
    config = SafetyConfig(**values)
    fast = SafetyFilter(config, Limits(2.0), native=True)
    slow = SafetyFilter(config, Limits(2.0), native=False)
    assert fast._turn_recoverable is not None and fast._turn_margin is not None
    args = (np.zeros(3), np.array([1.0, 0, 0]), np.array([1.0, 0, 0]),
            np.array([[50.0, 30.0, 0.0]]), np.zeros((1, 3)))  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = _outcome(lambda: fast.filter(*args))
        assert a == _outcome(lambda: slow.filter(*args))
        assert isinstance(a, tuple) and a[0] is RuntimeWarning
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert _outcome(lambda: fast.filter(*args)) == _outcome(lambda: slow.filter(*args))


def test_the_kernels_keep_no_references() -> None:
    """Every call and every decline releases what it took (a leaked list per call
    would show in the history's reference count)."""
    import sys

    fast, _ = _layers()
    sent = [(9.5, (1.0, 0.5, 0.0)), (9.9, (1.2, 0.4, 0.0))]
    kern = fast._predict_kernel
    before = sys.getrefcount(sent)
    for args in ((10.0, 1.0, 2.0, 0.0, 0.3, None), (10.0, 1.0, 2.0, 0.0, None, 0.0)):
        for _ in range(1000):
            kern(sent, *args, 1.0, 2.0, 0.0, 1.5, 0.2, 0.0)
    assert sys.getrefcount(sent) == before
    config = SafetyConfig(radius=5.0, turn_rate=0.3, delay=0.5)
    f = SafetyFilter(config, Limits(2.0), native=True)
    obs, vel = np.array([[10.0, 0.0, 0.0]]), np.zeros((1, 3))
    counts = sys.getrefcount(obs), sys.getrefcount(vel)
    for bad in (0.0, math.nan):
        for _ in range(1000):
            f._turn_recoverable(1.0, bad, 0.0, 0.0, 1.0, 0.0, obs, vel, 0.5, 5.0, 2.0, 0.0,
                                0.3, None, 0.0, 0.0, 1.0, 120, 0.0)  # fmt: skip
    assert (sys.getrefcount(obs), sys.getrefcount(vel)) == counts


def test_an_iterator_is_not_used_up() -> None:
    """A one-shot iterator of set-points: declined without being read."""
    fast, _ = _layers()
    items = iter([(9.5, (1.0, 0.5, 0.0))])
    state = (1.0, 2.0, 0.0, 1.5, 0.2, 0.0)
    assert fast._predict_kernel(items, 10.0, 1.0, 2.0, 0.0, 0.3, None, *state) is None
    assert next(items) == (9.5, (1.0, 0.5, 0.0))
