"""The benchmark's statistics on synthetic data with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexfollow.bench import stats


def test_t_interval_matches_the_textbook_formula() -> None:
    x = [1.0, 2.0, 3.0, 4.0, 5.0]  # mean 3, s = √2.5, t(0.975, 4) = 2.7764
    iv = stats.mean_ci(x)
    half = 2.7764 * math.sqrt(2.5) / math.sqrt(5)
    assert iv.mean == pytest.approx(3.0)
    assert iv.lo == pytest.approx(3.0 - half) and iv.hi == pytest.approx(3.0 + half)
    assert iv.n == 5 and iv.half_width == pytest.approx(half)


def test_t_quantiles_beyond_the_table_approach_the_normal() -> None:
    assert stats.t_quantile(30) == pytest.approx(2.0423)
    assert stats.t_quantile(31) == pytest.approx(2.0395, abs=5e-4)  # table value 2.0395
    assert stats.t_quantile(120) == pytest.approx(1.9799, abs=5e-4)
    assert stats.t_quantile(10_000) == pytest.approx(1.96, abs=1e-3)
    with pytest.raises(ValueError, match="df"):
        stats.t_quantile(0)


def test_the_interval_covers_the_true_mean_95_percent_of_the_time() -> None:
    rng = np.random.default_rng(7)
    trials, hits = 4000, 0
    for _ in range(trials):
        iv = stats.mean_ci(rng.normal(10.0, 3.0, size=5))
        assert iv.lo is not None and iv.hi is not None
        hits += iv.lo <= 10.0 <= iv.hi
    # Binomial(4000, 0.95): sd ≈ 0.0034; ±4 sd.
    assert abs(hits / trials - 0.95) < 0.014


def test_one_value_has_no_interval_and_bad_input_is_named() -> None:
    iv = stats.mean_ci([2.5])
    assert iv.mean == 2.5 and iv.lo is None and iv.hi is None and iv.half_width is None
    with pytest.raises(ValueError, match="empty"):
        stats.mean_ci([])
    with pytest.raises(ValueError, match="finite"):
        stats.mean_ci([1.0, math.nan])
    with pytest.raises(ValueError, match="same seeds"):
        stats.paired([1.0, 2.0], [1.0])


def test_pairing_removes_the_shared_seed_difficulty() -> None:
    # Per-seed difficulty varies a lot; a is always 0.5 m better than b.
    difficulty = np.array([1.0, 8.0, 3.0, 12.0, 5.0])
    wobble = np.array([0.02, -0.01, 0.0, 0.01, -0.02])
    a = difficulty - 0.5 + wobble
    b = difficulty
    # Unpaired, the intervals overlap heavily ...
    ia, ib = stats.mean_ci(a), stats.mean_ci(b)
    assert ia.hi is not None and ib.lo is not None and ia.hi > ib.lo
    # ... paired, the difference is clear, and the verdict says so.
    d = stats.paired(a, b)
    assert d.mean == pytest.approx(-0.5) and d.hi is not None and d.hi < 0.0
    assert stats.verdict(a, b) is stats.Verdict.WIN
    assert stats.verdict(b, a) is stats.Verdict.LOSS


def test_overlapping_noise_is_a_tie_and_tiny_differences_too() -> None:
    rng = np.random.default_rng(3)
    b = rng.normal(5.0, 1.0, size=5)
    a = b + np.array([0.3, -0.4, 0.2, -0.3, 0.25])  # mean +0.01, scatter 0.3
    assert stats.verdict(a, b) is stats.Verdict.TIE
    # Significant but below the floor: a tie.
    assert stats.verdict(b - 0.005, b) is stats.Verdict.TIE
    assert stats.verdict(b - 0.005, b, floor=0.0) is stats.Verdict.WIN


def test_collisions_decide_before_accuracy() -> None:
    good, bad = [1.0, 1.1, 0.9, 1.0, 1.05], [5.0, 5.1, 4.9, 5.0, 5.2]
    assert stats.verdict(good, bad, a_collisions=1) is stats.Verdict.LOSS
    assert stats.verdict(bad, good, b_collisions=2) is stats.Verdict.WIN
    # Both collided: back to the errors.
    assert stats.verdict(good, bad, a_collisions=1, b_collisions=3) is stats.Verdict.WIN
