"""Parameter dataclasses refuse bad values with errors naming the field and value."""

from __future__ import annotations

import math

import pytest

from flexfollow import Formation, Gains, Limits, Repulsion, RepulsionKind


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: Formation(-1.0, 0.0), r"Formation.distance must be ≥ 0, got -1.0"),
        (lambda: Formation(math.nan, 0.0), r"Formation.distance must be finite, got nan"),
        (lambda: Formation(1.0, math.inf), r"Formation.bearing_deg must be finite"),
        (lambda: Formation(1.0, 0.0, 91.0), r"Formation.elevation_deg must lie in \[-90, 90\]"),
        (lambda: Formation("ten", 0.0), r"Formation.distance must be a number, got 'ten'"),
        (lambda: Gains(-1.0, 0.0, 0.5, 1.0), r"Gains.k0 must be ≥ 0, got -1.0"),
        (lambda: Gains(1.0, -2.0, 0.5, 1.0), r"Gains.kl must be ≥ 0"),
        (lambda: Gains(1.0, 0.0, 1.5, 1.0), r"Gains.kp must lie in \[0, 1\], got 1.5"),
        (lambda: Gains(1.0, 0.0, -0.1, 1.0), r"Gains.kp must lie in \[0, 1\]"),
        (lambda: Gains(1.0, 0.0, 0.5, 0.0), r"Gains.ks must be > 0, got 0.0"),
        (lambda: Limits(0.0), r"Limits.u_max must be > 0, got 0.0"),
        (lambda: Limits(1.0, 2.0), r"Limits.u_min must be ≤ Limits.u_max, got u_min=2.0"),
        (lambda: Limits(1.0, -0.5), r"Limits.u_min must be ≥ 0"),
        (lambda: Repulsion(-1.0), r"Repulsion.strength must be ≥ 0"),
        (lambda: Repulsion(1.0, "soft"), r"Repulsion.kind must be one of 'paper', 'bounded'"),
        (lambda: Repulsion(1.0, "bounded"), r"Repulsion.radius is required"),
        (lambda: Repulsion(1.0, "paper", radius=0.0), r"Repulsion.radius must be > 0"),
        (lambda: Gains(True, 0.0, 0.5, 1.0), r"Gains.k0 must be a number, got the bool True"),
    ],
)
def test_bad_values_are_refused_with_field_and_value(build, match: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises((ValueError, TypeError), match=match):
        build()


def test_valid_values_are_normalised() -> None:
    f = Formation(10, 270)
    assert f.distance == 10.0 and isinstance(f.distance, float)
    assert f.bearing == pytest.approx(3 * math.pi / 2)
    assert Repulsion(200.0, "bounded", 30.0).kind is RepulsionKind.BOUNDED
    assert Gains.paper() == Gains(50.0, 20.0, 1.0, 20.0)


def test_parameters_are_frozen() -> None:
    f = Formation(10.0, 90.0)
    with pytest.raises(AttributeError):
        f.distance = 5.0  # type: ignore[misc]
