"""Ocean current, wind and GNSS noise: determinism and Gauss-Markov statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexfollow.sim.disturbances import Draws, GaussMarkov3, GnssNoise, OceanCurrent, Wind


def _lag_corr(x: np.ndarray, lag: int) -> float:
    x = x - x.mean()
    return float(np.dot(x[:-lag], x[lag:]) / np.dot(x, x))


@pytest.mark.parametrize("cls", [OceanCurrent, Wind])
def test_same_seed_is_bit_identical_and_seeds_differ(cls: type[OceanCurrent]) -> None:
    times = np.linspace(0.0, 900.0, 1777)
    a = cls((0.3, -0.1, 0.0), 0.02, 30.0, seed=11, vertical_scale=0.5)
    b = cls((0.3, -0.1, 0.0), 0.02, 30.0, seed=11, vertical_scale=0.5)
    c = cls((0.3, -0.1, 0.0), 0.02, 30.0, seed=12, vertical_scale=0.5)
    va = np.array([a.value(float(t)) for t in times])
    vb = np.array([b.value(float(t)) for t in times])
    vc = np.array([c.value(float(t)) for t in times])
    assert np.array_equal(va, vb)
    assert not np.allclose(va, vc)
    assert np.all(np.abs(va[:, 2]) > 0.0)  # vertical_scale > 0 gives a vertical walk


def test_values_do_not_depend_on_the_call_pattern() -> None:
    dense = OceanCurrent((0.1, 0.0, 0.0), 0.01, 100.0, seed=5, dt=0.5)
    sparse = OceanCurrent((0.1, 0.0, 0.0), 0.01, 100.0, seed=5, dt=0.5)
    rng = np.random.default_rng(0)
    query = rng.uniform(0.0, 2000.0, 50)
    far_first = [sparse.value(float(t)) for t in sorted(query, reverse=True)]
    for t in np.arange(0.0, 2000.0, 0.05):
        dense.value(float(t))
    for t, v in zip(sorted(query, reverse=True), far_first, strict=True):
        assert np.array_equal(dense.value(float(t)), v)
    np.testing.assert_array_equal(dense.values(query), np.array([sparse.value(t) for t in query]))


def test_values_are_linear_between_grid_points() -> None:
    wind = Wind((5.0, 0.0, 0.0), 0.5, 4.0, seed=3, dt=0.2)
    a, b = wind.value(2.0), wind.value(2.2)
    np.testing.assert_allclose(wind.value(2.05), a + 0.25 * (b - a), rtol=0, atol=1e-12)


def test_zero_sigma_is_the_constant_mean() -> None:
    cur = OceanCurrent((0.2, 0.1, 0.0), 0.0, seed=1)
    for t in (0.0, 3.3, 1e4):
        np.testing.assert_array_equal(cur.value(t), [0.2, 0.1, 0.0])


def test_gauss_markov_stationary_statistics() -> None:
    q, tau, dt = 0.05, 10.0, 1.0
    cur = OceanCurrent((0.4, -0.2, 0.0), q, tau, seed=2024, dt=dt)
    n = 200_000
    v = cur.values(np.arange(n) * dt)
    sigma = q * math.sqrt(tau / 2.0)
    assert cur.stationary_std == pytest.approx(sigma)
    n_eff = n * dt / (2.0 * tau)  # independent samples of a GM process
    for axis, mean in ((0, 0.4), (1, -0.2)):
        x = v[:, axis]
        assert abs(x.mean() - mean) < 5.0 * sigma / math.sqrt(n_eff)
        assert x.std() == pytest.approx(sigma, rel=5.0 / math.sqrt(2.0 * n_eff))
        for lag in (1, 10):
            assert _lag_corr(x, lag) == pytest.approx(math.exp(-lag * dt / tau), abs=0.03)
    assert np.all(v[:, 2] == 0.0)
    # Horizontal axes are independent.
    assert abs(np.corrcoef(v[:, 0], v[:, 1])[0, 1]) < 0.05


def test_statistics_do_not_depend_on_the_grid_step() -> None:
    # Exact discretisation: the same process on a coarse grid has the same std.
    q, tau = 0.3, 2.0
    fine = Wind((0.0, 0.0, 0.0), q, tau, seed=8, dt=0.05).values(np.arange(100_000) * 0.05)
    coarse = Wind((0.0, 0.0, 0.0), q, tau, seed=9, dt=1.5).values(np.arange(100_000) * 1.5)
    sigma = q * math.sqrt(tau / 2.0)
    assert fine[:, 0].std() == pytest.approx(sigma, rel=0.08)
    assert coarse[:, 0].std() == pytest.approx(sigma, rel=0.03)
    assert _lag_corr(coarse[:, 0], 1) == pytest.approx(math.exp(-1.5 / tau), abs=0.02)


def test_random_walk_increments() -> None:
    q, dt = 0.01, 2.0
    proc = GaussMarkov3(q, math.inf, seed=4, dt=dt)
    x = proc.values(np.arange(50_000) * dt)
    assert np.array_equal(x[0], np.zeros(3))
    inc = np.diff(x[:, 0])
    assert inc.std() == pytest.approx(q * math.sqrt(dt), rel=0.03)
    assert proc.stationary_std == math.inf


def test_from_std_sets_the_stationary_std() -> None:
    cur = OceanCurrent.from_std((0.0, 0.0, 0.0), 0.07, 300.0, seed=1)
    assert cur.stationary_std == pytest.approx(0.07)
    wind = Wind.from_std((1.0, 0.0, 0.0), 1.2, 3.0, seed=1)
    assert wind.stationary_std == pytest.approx(1.2)


def test_disturbance_validation_names_field_and_value() -> None:
    with pytest.raises(ValueError, match=r"OceanCurrent\.walk_sigma.*-0\.1"):
        OceanCurrent((0, 0, 0), -0.1, seed=0)
    with pytest.raises(ValueError, match=r"Wind\.time_constant.*0"):
        Wind((0, 0, 0), 0.1, 0.0, seed=0)
    with pytest.raises(ValueError, match=r"OceanCurrent\.mean"):
        OceanCurrent((0, 0), 0.1, seed=0)
    with pytest.raises(ValueError, match=r"t must be ≥ 0.*-1"):
        OceanCurrent((0, 0, 0), 0.1, seed=0).value(-1.0)


# --------------------------------------------------------------------------
# GNSS noise


def test_gnss_white_noise_statistics() -> None:
    noise = GnssNoise(1.5, 3.0, seed=7)
    truth = np.array([10.0, -5.0, 2.0])
    n = 20_000
    err = np.array([noise.apply(0.1 * k, truth) for k in range(n)]) - truth
    tol = 4.0 / math.sqrt(2.0 * n)
    assert err[:, 0].std() == pytest.approx(1.5, rel=tol)
    assert err[:, 1].std() == pytest.approx(1.5, rel=tol)
    assert err[:, 2].std() == pytest.approx(3.0, rel=tol)
    assert abs(err[:, 0].mean()) < 4.0 * 1.5 / math.sqrt(n)
    assert abs(_lag_corr(err[:, 0], 1)) < 4.0 / math.sqrt(n)


def test_gnss_correlated_noise_statistics() -> None:
    tau, step = 20.0, 1.0
    noise = GnssNoise(0.8, 1.6, seed=1, time_constant=tau)
    n = 100_000
    err = np.array([noise.error(step * k) for k in range(n)])
    n_eff = n * step / (2.0 * tau)
    assert err[:, 0].std() == pytest.approx(0.8, rel=5.0 / math.sqrt(2.0 * n_eff))
    assert err[:, 2].std() == pytest.approx(1.6, rel=5.0 / math.sqrt(2.0 * n_eff))
    assert _lag_corr(err[:, 1], 5) == pytest.approx(math.exp(-5.0 / tau), abs=0.03)
    # A repeated time returns the same error; going back is refused.
    assert noise.error(step * (n - 1)) == tuple(err[-1])
    with pytest.raises(ValueError, match="must not decrease"):
        noise.error(0.0)


def test_gnss_seeds_and_presets() -> None:
    p = np.zeros(3)
    a = [GnssNoise.standard(seed=3).apply(0.0, p) for _ in range(2)]
    assert np.array_equal(a[0], a[1])
    assert not np.array_equal(GnssNoise.standard(seed=4).apply(0.0, p), a[0])
    rtk = GnssNoise.rtk(seed=0)
    std = GnssNoise.standard(seed=0)
    assert rtk.sigma_horizontal == 0.02
    assert 1.0 <= std.sigma_horizontal <= 2.0
    with pytest.raises(ValueError, match=r"GnssNoise\.sigma_vertical.*-1"):
        GnssNoise(1.0, -1.0, seed=0)


# -- drawn a block at a time: the same numbers as one call at a time -------------


@pytest.mark.parametrize("block", [1, 2, 3, 7, 384])
def test_draws_give_the_generator_s_sequence_in_order(block: int) -> None:
    """Draws(fill) hands out rng's values in the order per-call draws give them,
    whatever the block and however one() and three() are mixed."""
    rng = np.random.default_rng(11)
    for seed in range(20):
        picks = rng.integers(0, 2, 200)  # 0: one(), 1: three()
        fast = Draws(np.random.default_rng(seed).standard_normal, block)
        ref = np.random.default_rng(seed)
        for p in picks:
            if p:
                assert fast.three() == tuple(ref.standard_normal(3).tolist())
            else:
                assert fast.one() == float(ref.standard_normal())
        uniform = Draws(np.random.default_rng(seed).random, block)
        ref = np.random.default_rng(seed)
        assert [uniform.one() for _ in range(500)] == [float(ref.random()) for _ in range(500)]


@pytest.mark.parametrize("block", [0, -3, 2.0, None, True])
def test_draws_refuse_a_block_that_is_not_a_positive_int(block: object) -> None:
    with pytest.raises(ValueError, match=r"Draws\.block"):
        Draws(np.random.default_rng(0).random, block)  # type: ignore[arg-type]


def test_value_is_the_array_interpolation_of_the_grid_bit_for_bit() -> None:
    """value(t) on floats equals x_k + f (x_{k+1} − x_k) computed on the grid's
    arrays (and the current's mean added after), at seeded random times,
    grid points and times a rounding error off them."""
    rng = np.random.default_rng(5)
    for seed in range(10):
        dt = float(rng.uniform(0.05, 3.0))
        current = OceanCurrent.from_std(
            (0.3, -0.2, 0.01), 0.1, 60.0, seed=seed, dt=dt, vertical_scale=0.5
        )
        process = current.process
        k = rng.integers(0, 2000, 300)
        times = np.concatenate([rng.uniform(0.0, 2000.0 * dt, 300), k * dt, k * dt + 1e-12])
        process.values(times)  # grows the grid
        grid = np.concatenate(process._chunks)
        for t in times.tolist():
            s = t / dt
            j = int(s)
            f = s - j
            ref = grid[j].copy() if f < 1e-9 else grid[j] + f * (grid[j + 1] - grid[j])
            assert process.value(t).tolist() == ref.tolist()
            assert current.value(t).tolist() == (ref + current.mean).tolist()


@pytest.mark.parametrize("tau", [0.0, 30.0])
def test_gnss_errors_are_those_of_three_draws_per_call(tau: float) -> None:
    """GnssNoise draws its normals a block at a time: the errors are those of the
    generator called for three normals at each time (white and correlated)."""
    noise = GnssNoise(1.5, 3.0, seed=9, time_constant=tau)
    rng = np.random.default_rng(9)
    sigma = np.array([1.5, 1.5, 3.0])
    err: np.ndarray | None = None
    t_last = -math.inf
    times = np.cumsum(np.random.default_rng(1).choice([0.0, 0.1, 0.7], 1500)).tolist()
    for t in times:
        if tau == 0.0:
            ref = rng.standard_normal(3) * sigma
        elif err is None:
            ref = err = rng.standard_normal(3) * sigma
        elif t > t_last:
            phi = math.exp(-(t - t_last) / tau)
            k = math.sqrt(-math.expm1(-2.0 * (t - t_last) / tau))
            a, b, c = rng.standard_normal(3).tolist()
            ex, ey, ez = err.tolist()
            ref = err = np.array(
                [phi * ex + k * 1.5 * a, phi * ey + k * 1.5 * b, phi * ez + k * 3.0 * c]
            )
        else:
            ref = err
        t_last = t
        assert noise.error(t) == tuple(ref.tolist())
