"""Hypothesis strategies for the guidance law's inputs."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from flexfollow import Formation, Gains, Limits, Repulsion

coord = st.floats(-500.0, 500.0, allow_nan=False)
vel_c = st.floats(-8.0, 8.0, allow_nan=False)


@st.composite
def vec3(draw: st.DrawFn, elem: st.SearchStrategy[float] = coord) -> np.ndarray:
    return np.array([draw(elem), draw(elem), draw(elem)])


@st.composite
def formations(draw: st.DrawFn) -> Formation:
    return Formation(
        draw(st.floats(0.0, 200.0)),
        draw(st.floats(-720.0, 720.0)),
        draw(st.floats(-90.0, 90.0)),
    )


@st.composite
def gains(draw: st.DrawFn, kp_min: float = 0.0) -> Gains:
    return Gains(
        draw(st.floats(0.0, 100.0)),
        draw(st.floats(0.0, 100.0)),
        draw(st.floats(kp_min, 1.0)),
        draw(st.floats(0.1, 100.0)),
    )


@st.composite
def limits(draw: st.DrawFn) -> Limits:
    u_max = draw(st.floats(0.05, 15.0))
    return Limits(u_max, draw(st.floats(0.0, u_max)))


@st.composite
def repulsions(draw: st.DrawFn) -> Repulsion | None:
    kind = draw(st.sampled_from([None, "paper", "bounded"]))
    if kind is None:
        return None
    radius = draw(st.floats(1.0, 100.0))
    return Repulsion(draw(st.floats(0.0, 1000.0)), kind, radius if kind == "bounded" else None)
