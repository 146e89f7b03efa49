"""The fastest any follower could be back in its slot after the MOOS-like turn.

The shipped ``moos_trail_turn`` scenario asks for the follower (30 m to port,
≤ 3 m/s, set-points 0.5 s late) to be back within 6 m of its slot ≤ 30 s after
the leader's 90° starboard turn begins, never closer than 24 m (0.8 D). This
script runs the scenario with the default profile, takes the true leader track
and slot E_true(t) from it, and solves :func:`flexfollow.bench.oracle.min_time_to_slot`
from the follower's state at the start of the turn: a follower that knows the
leader's whole future from that instant on, turns and accelerates without
limit, and only has to obey |v| ≤ 3 m/s. Its time is a lower bound for every
real follower (which also has to notice the turn first); the script prints it
with and without the set-point delay and the 24 m keep-out, beside what the
default profile measures.

Run: .venv/bin/python benchmarks/moos_turn_bound.py   (needs CasADi: pip install -e '.[oracle]')
"""

from __future__ import annotations

import numpy as np

from flexfollow.bench.oracle import min_time_to_slot
from flexfollow.cli import shipped_scenarios
from flexfollow.metrics import error_norm, error_vector
from flexfollow.scenario import build_world, load

RADIUS = 6.0
"""Back in the slot: within this distance of E_true [m] (the scenario's target)."""
KEEP_OUT = 24.0
HORIZON = 90.0
"""How much of the leader's future after the turn the bound looks at [s]."""
"""0.8 D [m]: the minimum separation the scenario's target allows."""


def main() -> None:
    sc = load(shipped_scenarios()["moos_trail_turn.toml"])
    follow = sc.vehicle("follower").follow
    assert follow is not None
    u_max = follow.u_max_mps
    delay = sc.vehicle("follower").command_delay_s
    r = build_world(sc).run(sc.scenario.duration_s)
    t = r.time
    lead, fol = r["leader"], r["follower"]
    k0 = int(np.flatnonzero(np.diff(lead.leg[:-1]) != 0)[0] + 1)  # the turn begins
    e = error_norm(r, "follower", leader="leader", horizontal=True)
    slot = fol.position[:, :2] + error_vector(r, "follower", leader="leader")[:, :2]
    after = t >= t[k0]
    outside = np.flatnonzero(after & (e > RADIUS))
    settle = float(t[outside[-1] + 1] - t[k0]) if outside.size else 0.0
    first = float(t[np.flatnonzero(after & (e <= RADIUS) & (t > t[k0] + 1.0))[0]] - t[k0])
    sep = float(np.min(np.linalg.norm((fol.position - lead.position)[:, :2], axis=1)))
    speed = float(np.max(np.linalg.norm(fol.velocity[:, :2], axis=1)))
    print(f"turn begins at t = {t[k0]:.2f} s; the follower is {e[k0]:.2f} m from its slot")
    print(f"default profile: back within {RADIUS:g} m for good {settle:.1f} s after the turn "
          f"begins (first inside again {first:.1f} s), min separation {sep:.1f} m, "
          f"top ground speed {speed:.2f} m/s")  # fmt: skip
    k1 = int(np.searchsorted(t, t[k0] + HORIZON))
    span = slice(k0, k1)
    start = (fol.position[k0, :2], fol.velocity[k0, :2])
    args = (t[span], slot[span], lead.position[span, :2], *start)
    print(f"lower bound (|v| ≤ {u_max:g} m/s, the future known from the turn's start):")
    for hold in (0.0, delay):
        for keep in (0.0, KEEP_OUT):
            sides = (1.0, -1.0) if keep > 0.0 else (1.0,)
            best = min(
                (min_time_to_slot(*args, v_max=u_max, radius=RADIUS, delay=hold,
                                  keep_out=keep, side=s) for s in sides),
                key=lambda m: m.time if m.success else np.inf,
            )  # fmt: skip
            flag = "" if best.success else f"  (IPOPT: {best.status})"
            print(f"  set-point delay {hold:3.1f} s, keep-out {keep:4.1f} m: within {RADIUS:g} m "
                  f"after {best.time:5.2f} s (min separation {best.min_separation:.1f} m)"
                  f"{flag}")  # fmt: skip


if __name__ == "__main__":
    main()
