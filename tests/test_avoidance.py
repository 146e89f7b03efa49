"""Repulsion (paper eq. 14 and the bounded form): direction, magnitude, reach."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexfollow import Repulsion
from flexfollow.avoidance import repulsion
from strategies import vec3


@given(d=vec3(), c=st.floats(0.1, 1000.0), kind=st.sampled_from(["paper", "bounded"]))
def test_push_points_away_from_the_neighbour(d: np.ndarray, c: float, kind: str) -> None:
    # d = neighbour − follower; the push must have a negative component along d.
    rep = Repulsion(c, kind, 1e6 if kind == "bounded" else None)
    nu = repulsion(d, rep)
    if np.linalg.norm(d) > 1e-6:
        assert float(nu @ d) < 0.0
        np.testing.assert_allclose(np.cross(nu, d), 0.0, atol=1e-9 * max(1.0, np.linalg.norm(nu)))


def test_paper_magnitude_is_c_over_d_squared() -> None:
    nu = repulsion(np.array([0.0, 10.0, 0.0]), Repulsion(200.0))
    np.testing.assert_allclose(nu, [0.0, -2.0, 0.0])


def test_bounded_vanishes_at_radius_and_is_continuous() -> None:
    rep = Repulsion(200.0, "bounded", 20.0)
    inside = repulsion(np.array([19.999, 0.0, 0.0]), rep)
    at = repulsion(np.array([20.0, 0.0, 0.0]), rep)
    assert np.linalg.norm(inside) < 1e-4
    np.testing.assert_array_equal(at, 0.0)
    np.testing.assert_allclose(
        repulsion(np.array([10.0, 0.0, 0.0]), rep), [-200.0 * (1 / 100 - 1 / 400), 0, 0]
    )


def test_paper_radius_is_a_cutoff() -> None:
    rep = Repulsion(200.0, "paper", radius=15.0)
    assert np.linalg.norm(repulsion(np.array([14.0, 0.0, 0.0]), rep)) == pytest.approx(200 / 196)
    np.testing.assert_array_equal(repulsion(np.array([16.0, 0.0, 0.0]), rep), 0.0)


def test_coincident_neighbour_contributes_nothing() -> None:
    np.testing.assert_array_equal(repulsion(np.zeros(3), Repulsion(100.0)), 0.0)


def test_batched_rows_match_single() -> None:
    rng = np.random.default_rng(5)
    d = rng.normal(scale=20.0, size=(50, 3))
    rep = Repulsion(150.0, "bounded", 25.0)
    batch = repulsion(d, rep)
    for i in range(50):
        np.testing.assert_allclose(batch[i], repulsion(d[i], rep), atol=1e-12)
