"""Regenerate the figures and numbers of docs/paper-reproduction.md.

Run: .venv/bin/python scripts/reproduce_paper.py
Writes docs/figures/*.png and docs/figures/claims.json, and prints the numbers
as Markdown. tests/test_claims.py asserts the same properties.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from flexfollow import metrics, plots
from flexfollow.cli import shipped_scenarios
from flexfollow.scenario import Scenario, build_world, load
from flexfollow.sim.world import SimResult, distance

OUT = Path(__file__).resolve().parent.parent / "docs" / "figures"


def run(file: str) -> tuple[Scenario, dict[str, SimResult]]:
    sc = load(shipped_scenarios()[file])
    results = {}
    for v in sc.variant_names():
        s = sc.variant(v)
        results[v] = build_world(s).run(s.scenario.duration_s)
    return sc, results


def switches(result: SimResult, name: str = "leader") -> list[float]:
    leg = result[name].leg[:-1]
    return [float(result.time[k]) for k in np.flatnonzero(np.diff(leg) != 0) + 1]


def r2(x: Any) -> Any:
    return None if x is None else round(float(x), 2)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    claims: dict[str, Any] = {}

    # C1 — Fig. 4
    _, res = run("fig4_gain_study.toml")
    c1 = {}
    for v, r in res.items():
        e = metrics.error_norm(r, "follower")[:-1]
        late = e[e.size // 2 :]
        c1[v] = {
            "assembly_time_s": r2(metrics.first_assembly_time(r, "follower")),
            "settled_time_s": r2(metrics.settled_time(r, "follower")),
            "physical_bound_s": r2(metrics.physical_bound(r, "follower", u_max=3.0)),
            "min_distance_m": r2(distance(r, "follower", "leader").min()),
            "late_error_mean_m": r2(late.mean()),
            "late_error_std_m": round(float(late.std()), 3),
        }
    claims["C1"] = c1
    plots.save(
        plots.plot_variants(res, "follower", "leader", title="Fig. 4 (C1)"), OUT / "c1_tracks.png"
    )
    fig = plots.plot_error(res["hybrid"], "follower")
    plots.save(fig, OUT / "c1_hybrid_error.png")

    # C2 — Fig. 5
    _, res = run("fig5_reference_changes.toml")
    r = res["base"]
    turns = switches(r)
    changes = metrics.reference_changes(r, "follower", boundaries=turns)
    d = distance(r, "follower", "leader")
    turn_rows = []
    for tt in turns:
        w = (r.time > tt - 60.0) & (r.time < tt + 200.0)
        turn_rows.append(
            {"turn_s": r2(tt), "min_distance_m": r2(d[w].min()),
             "reference_m": r2(np.nanmin(r["follower"].reference[w, 0]))}
        )  # fmt: skip
    claims["C2"] = {"changes": [c.to_dict() for c in changes], "turns": turn_rows}
    ev = {"leader": turns}
    plots.save(
        plots.plot_summary(r, "follower", "leader", events=ev["leader"], title="Fig. 5 (C2)"),
        OUT / "c2_summary.png",
    )

    # C3 — Fig. 6
    _, res = run("fig6_side_by_side.toml")
    r = res["base"]
    t = r.time
    speed = metrics.ground_speed(r, "follower", horizontal=True)
    quiet = t > 150.0
    for c in (300.0, 600.0, 900.0, 1200.0):
        quiet &= ~((t >= c) & (t < c + 150.0))
    claims["C3"] = {
        "changes": [c.to_dict() for c in metrics.reference_changes(r, "follower")],
        "speed_std_quiet_mps": round(float(np.std(speed[quiet])), 4),
        "course_alignment_rms_deg": r2(
            metrics.course_alignment(r, "follower", window=(1050, 1200)).rms
        ),
        "bearing_error_rms_deg": r2(metrics.bearing_error(r, "follower", window=(1050, 1200)).rms),
    }
    plots.save(
        plots.plot_summary(r, "follower", "leader", title="Fig. 6 (C3)"), OUT / "c3_summary.png"
    )

    # C4 — Fig. 7
    _, res = run("fig7_uav_avoidance.toml")
    c4 = {}
    for v, r in res.items():
        d = distance(r, "follower", "leader")
        after = r.time > 60.0
        c4[v] = {
            "min_distance_after_change_m": r2(d[after].min()),
            "at_s": r2(r.time[after][np.argmin(d[after])]),
            "final_distance_error_mean_m": r2(
                metrics.distance_error(r, "follower", window=(140.0, 160.0)).mean
            ),
        }
    claims["C4"] = c4
    plots.save(
        plots.plot_side_by_side(res, "follower", "leader", title="Fig. 7 (C4)"),
        OUT / "c4_side_by_side.png",
    )

    # C5 — USV over AUV
    _, res = run("usv_over_auv.toml")
    c5 = {}
    for v, r in res.items():
        off = distance(r, "usv", "auv", horizontal=True)
        leg = r["auv"].leg
        settled = r.time > 200.0
        st, tu = off[settled & (leg % 2 == 0)], off[settled & (leg % 2 == 1)]
        c5[v] = {
            "straight_median_m": r2(np.median(st)), "straight_p95_m": r2(np.percentile(st, 95)),
            "turn_median_m": r2(np.median(tu)), "turn_max_m": r2(tu.max()),
        }  # fmt: skip
    claims["C5"] = c5
    plots.save(
        plots.plot_tracks(res["nav data"], every_s=60.0, title="C5: USV over AUV"),
        OUT / "c5_tracks.png",
    )

    # C6 — towing pair
    _, res = run("towing_pair.toml")
    r = res["base"]
    tow = r.tows[0]
    t = r.time
    turn = switches(r)[0]
    straight = (t > 150.0) & (t < turn)
    after = t > 150.0
    d = distance(r, "follower", "leader")
    claims["C6"] = {
        "tension_median_straight_N": r2(np.median(tow.tension_a[straight])),
        "tension_max_N": r2(np.nanmax(tow.tension_max[after])),
        "stretch_median_straight_m": round(float(np.median(tow.stretch[straight])), 3),
        "chord_max_m": r2(np.nanmax(tow.chord[after])),
        "distance_range_m": [r2(d[after][:-1].min()), r2(d[after][:-1].max())],
    }
    plots.save(plots.plot_tow(r, events=[turn]), OUT / "c6_tow.png")
    plots.save(
        plots.plot_summary(r, "follower", "leader", events=[turn], title="C6"),
        OUT / "c6_summary.png",
    )

    # Others
    _, res = run("v_formation.toml")
    r = res["base"]
    sep = metrics.separation(r, window=(100.0, float(r.time[-1])))
    claims["v_formation"] = {"min_separation_after_100s": sep.to_dict()}
    plots.save(plots.plot_tracks(r, every_s=60.0, title="V formation"), OUT / "v_formation.png")
    _, res = run("chain.toml")
    r = res["base"]
    ft = switches(r)[0]
    w = (r.time > ft - 30.0) & (r.time < ft + 300.0)
    claims["chain"] = {
        n: {"turn_error_max_m": r2(metrics.error_norm(r, n)[w].max())} for n in ("first", "second")
    }

    (OUT / "claims.json").write_text(json.dumps(claims, indent=2) + "\n")
    print(json.dumps(claims, indent=2))


if __name__ == "__main__":
    main()
