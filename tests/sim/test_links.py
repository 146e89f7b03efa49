"""LeaderLink: rate, loss, latency, jitter/reordering, duplicates, determinism."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from flexfollow.sim.disturbances import GnssNoise
from flexfollow.sim.leaders import Circle
from flexfollow.sim.links import LeaderLink
from flexfollow.state import LeaderMeasurement

LEADER = Circle((0.0, 0.0, 0.0), 60.0, 2.0)


def run(
    link: LeaderLink, duration: float, dt: float = 0.01
) -> list[tuple[float, LeaderMeasurement]]:
    """The world's loop: offer, then receive, every step; (receive time, message)."""
    out: list[tuple[float, LeaderMeasurement]] = []
    for k in range(round(duration / dt) + 1):
        t = k * dt
        link.offer(t, LEADER.state(t))
        out.extend((t, m) for m in link.receive(t))
    return out


def test_samples_at_the_link_rate() -> None:
    link = LeaderLink(10.0, seed=0)
    got = run(link, 100.0)
    stamps = np.array([m.stamp for _, m in got])
    assert link.sent == len(got) == 1001
    np.testing.assert_allclose(np.diff(stamps), 0.1, atol=1e-9)
    # Zero latency: delivered in the step it was sampled, exact state.
    t, m = got[37]
    assert t == m.stamp
    truth = LEADER.state(m.stamp)
    np.testing.assert_array_equal(m.position, truth.position)
    assert m.velocity is not None
    np.testing.assert_array_equal(m.velocity, truth.velocity)
    assert m.heading == truth.heading and m.position_std is None


def test_rate_not_a_multiple_of_the_step() -> None:
    dt, rate = 0.05, 3.0
    link = LeaderLink(rate, seed=0)
    got = run(link, 60.0, dt)
    stamps = np.array([m.stamp for _, m in got])
    assert len(stamps) == math.floor(60.0 * rate) + 1  # the mean rate is exact
    nominal = np.arange(len(stamps)) / rate
    lag = stamps - nominal
    assert np.all(lag >= -1e-9) and np.all(lag < dt)


def test_slow_simulator_caps_the_rate() -> None:
    link = LeaderLink(50.0, seed=0)
    got = run(link, 10.0, dt=0.1)
    assert link.sent == len(got) == 101


def test_loss_fraction_is_binomial() -> None:
    loss, n = 0.3, 20_000
    link = LeaderLink(100.0, loss=loss, seed=42)
    got = run(link, (n - 1) / 100.0)
    assert link.sent == n
    assert link.dropped + link.delivered == n and len(got) == link.delivered
    sd = math.sqrt(loss * (1 - loss) / n)
    assert abs(link.dropped / n - loss) < 4.0 * sd


def test_no_loss_and_total_loss() -> None:
    none = LeaderLink(20.0, loss=0.0, seed=1)
    run(none, 20.0)
    assert none.dropped == 0
    everything = LeaderLink(20.0, loss=1.0, seed=1)
    assert run(everything, 20.0) == [] and everything.dropped == everything.sent > 0


@pytest.mark.parametrize("kind", ["uniform", "half-normal"])
def test_latency_is_respected(kind: str) -> None:
    latency, jitter, dt = 0.35, 0.2, 0.01
    link = LeaderLink(10.0, latency=latency, jitter=jitter, jitter_kind=kind, seed=9)
    got = run(link, 200.0, dt)
    delays = np.array([t - m.stamp for t, m in got])
    assert np.all(delays >= latency - 1e-9)
    # Arrival is the first step at or after stamp + delay.
    if kind == "uniform":
        assert np.all(delays <= latency + jitter + dt + 1e-9)
        assert np.mean(delays) == pytest.approx(latency + jitter / 2 + dt / 2, abs=0.01)
    else:
        assert np.mean(delays) == pytest.approx(
            latency + jitter * math.sqrt(2 / math.pi) + dt / 2, abs=0.01
        )
    timed = [a for a, _ in LeaderLink(10.0, latency=latency, seed=0).receive_timed(0.0)]
    assert timed == []


def test_fixed_latency_delivers_exactly_late() -> None:
    link = LeaderLink(5.0, latency=0.3, seed=0)
    got = run(link, 10.0, 0.05)
    assert all(abs((t - m.stamp) - 0.3) < 1e-9 for t, m in got)
    # Samples of the last 0.3 s are still in flight.
    assert link.pending == link.sent - len(got) == 2
    assert max(m.stamp for _, m in got) == pytest.approx(10.0 - 0.4)


def _order_breaks(got: list[tuple[float, LeaderMeasurement]]) -> int:
    stamps = [m.stamp for _, m in got]
    return sum(b < a for a, b in itertools.pairwise(stamps))


def test_reordering_only_with_jitter() -> None:
    period = 0.1
    assert _order_breaks(run(LeaderLink(1 / period, latency=0.4, seed=3), 100.0)) == 0
    small = LeaderLink(1 / period, latency=0.4, jitter=0.5 * period, seed=3)
    assert _order_breaks(run(small, 100.0)) == 0  # jitter < period cannot reorder
    large = LeaderLink(1 / period, latency=0.4, jitter=3 * period, seed=3)
    got = run(large, 100.0)
    assert _order_breaks(got) > 10
    # Arrival order is still non-decreasing.
    arrivals = [t for t, _ in got]
    assert arrivals == sorted(arrivals)


def test_duplicates() -> None:
    dup, n = 0.25, 10_000
    link = LeaderLink(100.0, latency=0.05, jitter=0.05, duplicate=dup, loss=0.1, seed=5)
    t_end = (n - 1) / 100.0
    got = run(link, t_end)
    got += [(t_end + 1.0, m) for m in link.receive(t_end + 1.0)]  # flush
    kept = link.sent - link.dropped
    assert link.pending == 0
    assert link.delivered == len(got) == kept + link.duplicated
    assert abs(link.duplicated / kept - dup) < 4.0 * math.sqrt(dup * (1 - dup) / kept)
    stamps = [m.stamp for _, m in got]
    assert len(set(stamps)) == kept


def test_deterministic_per_seed() -> None:
    def make(seed: int) -> LeaderLink:
        return LeaderLink(
            10.0,
            latency=0.1,
            jitter=0.3,
            loss=0.2,
            duplicate=0.1,
            position_noise=GnssNoise(0.5, 1.0, seed=seed + 100),
            seed=seed,
        )

    a, b, c = run(make(1), 60.0), run(make(1), 60.0), run(make(2), 60.0)
    key = [(t, m.stamp, tuple(m.position)) for t, m in a]
    assert key == [(t, m.stamp, tuple(m.position)) for t, m in b]
    assert key != [(t, m.stamp, tuple(m.position)) for t, m in c]


def test_position_noise_and_reported_std() -> None:
    sigma = 0.7
    link = LeaderLink(
        20.0,
        position_noise=GnssNoise(sigma, 2 * sigma, seed=4),
        seed=0,
        include_velocity=False,
        include_heading=False,
    )
    got = run(link, 200.0)
    err = np.array([m.position - LEADER.state(m.stamp).position for _, m in got])
    n = len(err)
    assert err[:, 0].std() == pytest.approx(sigma, rel=4 / math.sqrt(2 * n))
    assert err[:, 2].std() == pytest.approx(2 * sigma, rel=4 / math.sqrt(2 * n))
    m = got[0][1]
    assert m.position_std == sigma and m.velocity is None and m.heading is None
    assert m.is_finite()


def test_noise_does_not_depend_on_loss() -> None:
    def positions(loss: float) -> dict[float, tuple[float, ...]]:
        link = LeaderLink(10.0, loss=loss, position_noise=GnssNoise(1.0, 1.0, seed=8), seed=3)
        return {m.stamp: tuple(m.position) for _, m in run(link, 50.0)}

    full, lossy = positions(0.0), positions(0.5)
    assert 0 < len(lossy) < len(full)
    assert all(full[s] == p for s, p in lossy.items())


def test_velocity_noise() -> None:
    link = LeaderLink(50.0, velocity_noise_std=0.1, seed=6)
    got = run(link, 100.0)
    err = np.array([m.velocity - LEADER.state(m.stamp).velocity for _, m in got])  # type: ignore[operator]
    assert err[:, 1].std() == pytest.approx(0.1, rel=0.1)
    assert got[0][1].velocity_std == 0.1


def test_link_validation_names_field_and_value() -> None:
    with pytest.raises(ValueError, match=r"LeaderLink\.loss.*1\.5"):
        LeaderLink(10.0, loss=1.5, seed=0)
    with pytest.raises(ValueError, match=r"LeaderLink\.rate_hz.*0"):
        LeaderLink(0.0, seed=0)
    with pytest.raises(ValueError, match=r"LeaderLink\.jitter_kind.*'gauss'"):
        LeaderLink(1.0, jitter_kind="gauss", seed=0)
    link = LeaderLink(1.0, seed=0)
    link.offer(5.0, LEADER.state(5.0))
    with pytest.raises(ValueError, match="must not decrease"):
        link.offer(4.0, LEADER.state(4.0))


@pytest.mark.parametrize("kind", ["uniform", "half-normal"])
def test_draws_are_those_of_one_generator_call_each(kind: str) -> None:
    """The link draws loss, jitter, duplicates and velocity noise a block at a
    time (flexfollow.sim.disturbances.Draws): every message, its arrival time and
    its velocity are those of the generators called once per draw, in order."""
    link = LeaderLink(
        10.0, latency=0.2, jitter=0.3, loss=0.3, duplicate=0.25, seed=7,
        jitter_kind=kind, velocity_noise_std=0.4,
    )  # fmt: skip
    loss, jit, dup, vel = (np.random.default_rng(s) for s in np.random.SeedSequence(7).spawn(4))

    def delay() -> float:
        if kind == "uniform":
            return 0.2 + 0.3 * float(jit.random())
        return 0.2 + 0.3 * abs(float(jit.standard_normal()))

    expected: list[tuple[float, float, list[float]]] = []  # (stamp, arrival, velocity)
    for k in range(3000):
        t = k * 0.1
        s = LEADER.state(t)
        v = (s.velocity + 0.4 * vel.standard_normal(3)).tolist()
        if float(loss.random()) < 0.3:
            continue
        expected.append((t, t + delay(), v))
        if float(dup.random()) < 0.25:
            expected.append((t, t + delay(), v))
    got: list[tuple[float, float, list[float]]] = []
    for k in range(3000):
        t = k * 0.1
        link.offer(t, LEADER.state(t))
        got.extend((m.stamp, a, m.velocity.tolist()) for a, m in link.receive_timed(t))
    got.extend((m.stamp, a, m.velocity.tolist()) for a, m in link.receive_timed(1e9))
    assert len(got) == len(expected) > 1000
    assert sorted(got) == sorted(expected)
