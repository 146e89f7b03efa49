"""The fastest any follower could be back in its slot after the MOOS-like turn.

The shipped ``moos_trail_turn`` scenario asks for the follower (30 m to port,
≤ 3 m/s, set-points 0.5 s late) to be back within 6 m of its slot ≤ 30 s after
the leader's 90° starboard turn begins, never closer than 24 m (0.8 D). This
script runs the scenario with the default profile, takes the true leader track
and slot E_true(t) from it, and asks when a follower could be within 6 m of the
slot again after the swinging slot has left it:

* for any follower whose speed over ground is ≤ 3 m/s
  (:func:`flexfollow.bench.oracle.reentry_time`: the reachable disc; exact
  from a known state), from the default profile's state when the turn begins,
  with and without the delay, and (a slightly loose bound: the spread applies
  from the start) from any state within 0.3 m and 0.3 m/s of the slot's;
* with the 24 m keep-out as well, by IPOPT
  (:func:`flexfollow.bench.oracle.min_time_to_slot`, a local optimum of a
  non-convex problem: the best of two starts, not a proven minimum).

Run: .venv/bin/python benchmarks/moos_turn_bound.py   (needs CasADi: pip install -e '.[oracle]')
"""

from __future__ import annotations

import numpy as np

from flexfollow.bench.oracle import min_time_to_slot, reentry_time
from flexfollow.cli import shipped_scenarios
from flexfollow.metrics import error_norm, error_vector
from flexfollow.scenario import build_world, load

RADIUS = 6.0
"""Back in the slot: within this distance of E_true [m] (the scenario's target)."""
KEEP_OUT = 24.0
"""0.8 D [m]: the minimum separation the scenario's target allows."""
HORIZON = 90.0
"""How much of the leader's future after the turn the bound looks at [s]."""
SLOT_TOLERANCE = (0.3, 0.3)
"""(position [m], velocity [m/s]) of "holding the slot" when the turn begins."""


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
    sep = float(np.min(np.linalg.norm((fol.position - lead.position)[:, :2], axis=1)))
    speed = float(np.max(np.linalg.norm(fol.velocity[:, :2], axis=1)))
    print(f"turn begins at t = {t[k0]:.2f} s; the follower is {e[k0]:.2f} m from its slot")
    print(f"default profile: back within {RADIUS:g} m for good {settle:.1f} s after the turn "
          f"begins, min separation {sep:.1f} m, top ground speed {speed:.2f} m/s")  # fmt: skip
    span = slice(k0, int(np.searchsorted(t, t[k0] + HORIZON)))
    ts, es = t[span], slot[span]
    p0, v0 = fol.position[k0, :2], fol.velocity[k0, :2]
    # the slot's velocity on the straight leg, before the turn moves it
    slot_v = (slot[k0 - 1] - slot[k0 - 2]) / (t[k0 - 1] - t[k0 - 2])
    dp, dv = SLOT_TOLERANCE
    print(f"lower bounds (|v| ≤ {u_max:g} m/s; no keep-out; the future known from the "
          f"turn's start):")  # fmt: skip
    cases = [
        ("the profile's state, no delay", p0, v0, 0.0, 0.0),
        (f"the profile's state, {delay:g} s delay", p0, v0, delay, 0.0),
        (f"any state within {dp:g} m, {dv:g} m/s of the slot's, {delay:g} s delay",
         slot[k0], slot_v, delay, dp + dv * delay),
    ]  # fmt: skip
    escape = 0.0
    for label, pos, vel, hold, spread in cases:
        b = reentry_time(ts, es, pos, vel, v_max=u_max, radius=RADIUS, delay=hold,
                         start_radius=spread)  # fmt: skip
        if hold == delay and spread == 0.0 and b.escape is not None:
            escape = b.escape
        if b.escape is None or b.reentry is None:
            print(f"  {label}: {'never out of reach' if b.escape is None else 'never back'}")
            continue
        print(f"  {label}: out of reach from {b.escape:.2f} s, back within {RADIUS:g} m "
              f"for good at {b.reentry:.2f} s at the earliest")  # fmt: skip
    best = min(
        (min_time_to_slot(ts, es, lead.position[span, :2], p0, v0, v_max=u_max, radius=RADIUS,
                          delay=delay, keep_out=KEEP_OUT, side=s, not_before=escape)
         for s in (1.0, -1.0)),
        key=lambda m: m.time if m.success else np.inf,
    )  # fmt: skip
    flag = "" if best.success else f" (IPOPT: {best.status})"
    print(f"with the {KEEP_OUT:g} m keep-out too (IPOPT, a local optimum): back at "
          f"{best.time:.2f} s, min separation {best.min_separation:.1f} m{flag}")  # fmt: skip


if __name__ == "__main__":
    main()
