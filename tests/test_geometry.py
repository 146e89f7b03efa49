"""Geometry: eq. 2, the leader frame, NED/ENU helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from flexfollow.geometry import (
    enu_to_ned,
    enu_yaw_to_heading,
    heading_to_enu_yaw,
    leader_frame,
    ned_to_enu,
    rotation_matrix,
    skew,
    wrap_pi,
)
from strategies import vec3

angles = st.floats(-2 * math.pi, 2 * math.pi)


@given(axis=vec3(st.floats(-1, 1)), angle=angles)
def test_rotation_is_orthonormal_and_keeps_its_axis(axis: np.ndarray, angle: float) -> None:
    if np.linalg.norm(axis) < 1e-3:
        return
    r = rotation_matrix(axis, angle)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    np.testing.assert_allclose(r @ axis, axis, atol=1e-12)


def test_rotation_about_down_turns_north_to_east() -> None:
    # NED: a positive rotation about +z (down) is clockwise seen from above.
    r = rotation_matrix([0.0, 0.0, 1.0], math.pi / 2)
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


@given(a=vec3(), b=vec3())
def test_skew_is_the_cross_product(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-9)


def test_rotation_refuses_a_zero_axis() -> None:
    with pytest.raises(ValueError, match="axis must not vanish"):
        rotation_matrix([0.0, 0.0, 0.0], 1.0)


@given(t=vec3(st.floats(-1, 1)), kind=st.sampled_from(["course", "velocity"]))
def test_leader_frame_is_right_handed_and_orthonormal(t: np.ndarray, kind: str) -> None:
    x, y, z = leader_frame(t, kind)
    m = np.stack([x, y, z])
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(np.cross(x, y), z, atol=1e-12)
    assert y[2] == 0.0  # ŷ is horizontal (starboard)
    if kind == "course":
        assert x[2] == 0.0


def test_leader_frame_batched_matches_rows() -> None:
    rng = np.random.default_rng(3)
    t = rng.normal(size=(20, 3))
    t[0] = [0.0, 0.0, 1.0]  # vertical: falls back to north
    xs, ys, zs = leader_frame(t, "velocity")
    for i in range(20):
        x, y, z = leader_frame(t[i], "velocity")
        np.testing.assert_allclose([xs[i], ys[i], zs[i]], [x, y, z], atol=1e-12)
    np.testing.assert_allclose(xs[0], [1.0, 0.0, 0.0])


def test_ned_enu_swap_and_round_trip() -> None:
    ned = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]])
    np.testing.assert_array_equal(ned_to_enu(ned), [[2.0, 1.0, -3.0], [5.0, -4.0, 6.0]])
    np.testing.assert_array_equal(enu_to_ned(ned_to_enu(ned)), ned)
    with pytest.raises(ValueError, match="last axis must have length 3"):
        ned_to_enu([1.0, 2.0])


@given(h=st.floats(0.0, 2 * math.pi, exclude_max=True))
def test_heading_yaw_round_trip(h: float) -> None:
    assert enu_yaw_to_heading(heading_to_enu_yaw(h)) == pytest.approx(h % (2 * math.pi), abs=1e-12)


def test_heading_to_yaw_examples() -> None:
    assert heading_to_enu_yaw(0.0) == pytest.approx(math.pi / 2)  # north = +90° ENU yaw
    assert heading_to_enu_yaw(math.pi / 2) == pytest.approx(0.0)  # east = 0 ENU yaw
    assert wrap_pi(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_pi(-math.pi) == pytest.approx(math.pi)
