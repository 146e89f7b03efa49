"""Each shipped vehicle's ``time_constant`` (speed) and ``course_time_constant``
are what its model and autopilot actually do: 63 % of a step, measured here.

Speed step: half → three quarters of the top speed (the multirotor: of its
10 m/s benchmark limit). Course step: 30° at half the top speed. The declared
figures were measured with this very procedure; the tolerance (±10 %, at
least one step of 0.05 s) lets a model change that keeps the response pass,
and makes one that changes it fail.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from flexfollow.controller import LeaderInput
from flexfollow.sim.world import Body, World
from flexfollow.state import Command, VehicleState
from flexfollow.vehicles.auv import remus100
from flexfollow.vehicles.base import Vehicle
from flexfollow.vehicles.multirotor import multirotor
from flexfollow.vehicles.simple_marine import simple_marine
from flexfollow.vehicles.usv import cybership2, otter, telemetron

STEP_AT = 100.0


class _Step:
    """Commands ``v0`` until ``STEP_AT``, then ``v1``."""

    def __init__(self, v0: list[float], v1: list[float]) -> None:
        self.v0, self.v1 = np.array(v0), np.array(v1)

    def update(self, t: float, own: VehicleState, leader: LeaderInput) -> Command:
        return Command.from_velocity(t, self.v1 if t >= STEP_AT else self.v0)


def _t63(vehicle: Vehicle, depth: float, v0: list[float], v1: list[float], course: bool) -> float:
    speed = math.hypot(v0[0], v0[1])
    body = Body("v", vehicle, _Step(v0, v1), position=np.array([0.0, 0.0, depth]), speed=speed)
    r = World([body], dt=0.05).run(400.0)
    v = r["v"].velocity
    y = np.unwrap(np.arctan2(v[:, 1], v[:, 0])) if course else np.hypot(v[:, 0], v[:, 1])
    t = r.time
    y0, yf = y[np.searchsorted(t, STEP_AT)], y[-1]
    reached = (t >= STEP_AT) & (np.abs(y - y0) >= 0.632 * abs(yf - y0))
    assert reached.any()
    return float(t[reached][0] - STEP_AT)


CASES: list[tuple[str, Callable[[], Vehicle], float, float]] = [
    ("otter", otter, 0.0, 3.0),
    ("cybership2", cybership2, 0.0, 1.0),
    ("telemetron", telemetron, 0.0, 9.5),
    ("remus100", remus100, 20.0, 2.5),
    ("multirotor", multirotor, -30.0, 10.0),
    ("simple_marine", simple_marine, 0.0, 5.0),
]


@pytest.mark.parametrize(("name", "factory", "depth", "top"), CASES, ids=[c[0] for c in CASES])
def test_declared_time_constants_are_measured(
    name: str, factory: Callable[[], Vehicle], depth: float, top: float
) -> None:
    vehicle = factory()
    u = 0.5 * top
    tau_u = _t63(vehicle, depth, [u, 0.0, 0.0], [0.75 * top, 0.0, 0.0], course=False)
    a = math.radians(30.0)
    tau_c = _t63(vehicle, depth, [u, 0.0, 0.0], [u * math.cos(a), u * math.sin(a), 0.0], True)
    resp = vehicle.response
    assert resp.time_constant == pytest.approx(tau_u, rel=0.1, abs=0.05), name
    assert resp.course_lag == pytest.approx(tau_c, rel=0.1, abs=0.05), name


def test_gains_follow_the_vehicle() -> None:
    """The slow AUV heading loop gets a long look-ahead, the quick boat a short one."""
    from flexfollow import Gains

    auv = Gains.for_vehicle(remus100(0.5).response, 1.5, u_max=2.5)
    boat = Gains.for_vehicle(simple_marine(0.5).response, 2.0, u_max=4.0)
    # Δ_E = U (2 τ_χ + 4 τ_d): 1.5 · (65 + 2) m and 2 · (1.9 + 2) m.
    assert auv.k0 + auv.kl == pytest.approx(1.5 * (2 * 32.5 + 2.0))
    assert boat.k0 + boat.kl == pytest.approx(2.0 * (2 * 0.95 + 2.0))
    # k_s = u_max (2 τ_u + 4 τ_d).
    assert auv.ks == pytest.approx(2.5 * (2 * 2.15 + 2.0))
    assert boat.ks == pytest.approx(4.0 * (2 * 0.85 + 2.0))
    assert multirotor().response.accepts_acceleration
    assert multirotor(0.1).response.lead_time == pytest.approx(0.1)  # the delay only
    assert otter(0.5).response.lead_time == pytest.approx(0.5 + 6.8)
