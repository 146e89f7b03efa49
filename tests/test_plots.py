"""Report figures: structure (axes, line data, connectors, phases, references), not pixels."""

from __future__ import annotations

import dataclasses
import math
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from flexfollow import metrics, plots
from flexfollow.demo import build as build_demo
from flexfollow.guidance import Phase
from flexfollow.sim.world import SimResult, TowTrack, VehicleTrack, distance, relative_bearing

# ---------------------------------------------------------------------------
# Fixtures: one short real run, and synthetic results with known geometry
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def demo() -> SimResult:
    return build_demo(1).run(120.0)


def _track(
    name: str,
    pos: np.ndarray,
    *,
    time: np.ndarray,
    leader: str | None = None,
    phase: np.ndarray | None = None,
    reference: np.ndarray | None = None,
    error: np.ndarray | None = None,
) -> VehicleTrack:
    n = pos.shape[0]
    nan3 = np.full((n, 3), np.nan)
    vel = np.gradient(pos, time, axis=0)
    known: dict[str, object] = dict(
        name=name,
        position=pos,
        velocity=vel,
        heading=np.arctan2(vel[:, 1], vel[:, 0]),
        yaw_rate=np.zeros(n),
        command=nan3,
        status=np.full(n, -1, dtype=np.int8),
        error=nan3 if error is None else error,
        lookahead=np.full(n, np.nan),
        equilibrium=nan3,
        formation_vector=nan3,
        phase=np.full(n, -1, dtype=np.int8) if phase is None else phase.astype(np.int8),
        reference=nan3 if reference is None else reference,
        state=np.zeros((n, 0)),
        actuator=np.zeros((n, 0)),
        state_names=(),
        actuator_names=(),
        leader=leader,
        planar=True,
    )
    # Per-sample logs added to VehicleTrack later (e.g. ``leg``): "none" (−1).
    for f in dataclasses.fields(VehicleTrack):
        known.setdefault(f.name, np.full(n, -1, dtype=np.int16))
    return VehicleTrack(**known)  # type: ignore[arg-type]


def synthetic(
    psi_deg: np.ndarray | None = None,
    *,
    dist: float = 30.0,
    duration: float = 100.0,
    dt: float = 0.5,
    ref_psi: np.ndarray | float = 270.0,
    phase: np.ndarray | None = None,
    tows: tuple[TowTrack, ...] = (),
) -> SimResult:
    """Leader northbound at 1 m/s; follower at ``dist`` and bearing ``psi_deg``(t)."""
    t = np.arange(round(duration / dt) + 1) * dt
    n = t.size
    lead = np.column_stack([t, np.zeros(n), np.zeros(n)])
    psi = np.full(n, 270.0) if psi_deg is None else psi_deg
    rel = dist * np.column_stack([np.cos(np.radians(psi)), np.sin(np.radians(psi)), np.zeros(n)])
    ref = np.column_stack([np.full(n, dist), np.broadcast_to(ref_psi, (n,)), np.zeros(n)])
    ref[-1] = np.nan  # as in a real run: no controller output at the last sample
    if phase is None:
        phase = np.concatenate([np.zeros(40), np.ones(60), np.full(n - 100, 2)])
    err = np.column_stack([np.linspace(50.0, 0.01, n), np.zeros(n), np.zeros(n)])
    return SimResult(
        time=t,
        dt=dt,
        names=("leader", "follower"),
        tracks=(
            _track("leader", lead, time=t),
            _track(
                "follower",
                lead + rel,
                time=t,
                leader="leader",
                phase=phase,
                reference=ref,
                error=err,
            ),
        ),
        link_counters={},
        tows=tows,
    )


def by_gid(ax: Axes, gid: str) -> list[Line2D]:
    return [ln for ln in ax.get_lines() if ln.get_gid() == gid]


def one_line(ax: Axes, gid: str) -> Line2D:
    found = by_gid(ax, gid)
    assert len(found) == 1, f"{gid}: {len(found)} lines"
    return found[0]


def connectors(ax: Axes) -> LineCollection:
    found = [c for c in ax.collections if c.get_gid() == "connectors"]
    assert len(found) == 1
    assert isinstance(found[0], LineCollection)
    return found[0]


def phase_spans(ax: Axes) -> list[tuple[str, float, float]]:
    """(gid, t0, t1) of every shaded phase run: one collection of spans per phase."""
    out = []
    for c in ax.collections:
        gid = c.get_gid()
        if gid and gid.startswith("phase:"):
            assert isinstance(c, PolyCollection)
            for path in c.get_paths():
                x = path.vertices[:, 0]
                out.append((gid, float(x.min()), float(x.max())))
    return sorted(out, key=lambda s: s[1])


def legend_texts(fig: Figure) -> list[str]:
    legends = [*fig.legends, *(a.get_legend() for a in fig.axes)]
    return [t.get_text() for lg in legends if lg is not None for t in lg.get_texts()]


# ---------------------------------------------------------------------------
# Headless, no pyplot
# ---------------------------------------------------------------------------


def test_plots_never_import_pyplot(tmp_path: Path) -> None:
    code = f"""
import sys
from flexfollow import plots
from flexfollow.demo import build
r = build(1).run(20.0)
plots.save(plots.plot_summary(r, "follower", "leader", every_s=5.0), {str(tmp_path / "s.png")!r})
assert "matplotlib.pyplot" not in sys.modules, "pyplot was imported"
print("ok")
"""
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
    assert (tmp_path / "s.png").stat().st_size > 0


# ---------------------------------------------------------------------------
# Position tracks
# ---------------------------------------------------------------------------


def test_tracks_are_north_up_east_right_with_equal_aspect(demo: SimResult) -> None:
    fig = plots.plot_tracks(demo, title="demo")
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    for name in demo.names:
        line = one_line(ax, f"track:{name}")
        np.testing.assert_array_equal(line.get_xdata(), demo[name].position[:, 1])
        np.testing.assert_array_equal(line.get_ydata(), demo[name].position[:, 0])
        start, end = one_line(ax, f"start:{name}"), one_line(ax, f"end:{name}")
        assert np.asarray(start.get_xdata())[0] == demo[name].position[0, 1]
        assert np.asarray(end.get_ydata())[0] == demo[name].position[-1, 0]
    assert one_line(ax, "track:leader").get_color() == "tab:blue"
    assert one_line(ax, "track:follower").get_color() == "tab:orange"
    assert ax.get_aspect() == 1.0
    assert "east" in ax.get_xlabel() and "[m]" in ax.get_xlabel()
    assert "north" in ax.get_ylabel() and "[m]" in ax.get_ylabel()
    assert ax.get_title() == "demo"
    assert {"leader", "follower", "start", "end"} <= set(legend_texts(fig))


@pytest.mark.parametrize("every_s", [30.0, 7.0, 120.0, 200.0])
def test_one_gray_connector_per_sync_time_with_squares_at_both_ends(
    demo: SimResult, every_s: float
) -> None:
    ax = plots.plot_tracks(demo, every_s=every_s).axes[0]
    duration = demo.time[-1] - demo.time[0]
    n = math.floor(duration / every_s + 1e-9) + 1
    segs = connectors(ax).get_segments()
    assert len(segs) == n
    k = np.round(np.arange(n) * every_s / demo.dt).astype(int)
    f, lead = demo["follower"].position, demo["leader"].position
    for seg, i in zip(segs, k, strict=True):
        np.testing.assert_allclose(seg, [[f[i, 1], f[i, 0]], [lead[i, 1], lead[i, 0]]])
    for name in demo.names:
        sq = one_line(ax, f"samples:{name}")
        assert sq.get_marker() == "s"
        np.testing.assert_array_equal(sq.get_xdata(), demo[name].position[k, 1])
    rgba = np.asarray(connectors(ax).get_colors())[0]
    assert rgba[0] == rgba[1] == rgba[2] and 0.3 < rgba[0] < 0.9  # gray


def test_tracks_of_a_subset_and_into_given_axes(demo: SimResult) -> None:
    fig = Figure()
    ax = fig.add_subplot()
    assert plots.plot_tracks(demo, names=["leader"], ax=ax) is fig
    assert by_gid(ax, "track:follower") == []
    assert not [c for c in ax.collections if c.get_gid() == "connectors"]
    with pytest.raises(KeyError, match="nobody"):
        plots.plot_tracks(demo, names=["nobody"])
    with pytest.raises(ValueError, match="every_s"):
        plots.plot_tracks(demo, every_s=0.0)


# ---------------------------------------------------------------------------
# Time plots
# ---------------------------------------------------------------------------


def test_distance_and_bearing_against_dashed_references(demo: SimResult) -> None:
    fig = plots.plot_distance_bearing(demo, "follower", "leader", events=(30.0, 90.0))
    assert len(fig.axes) == 2
    ax_d, ax_b = fig.axes
    np.testing.assert_array_equal(
        one_line(ax_d, "distance").get_ydata(), distance(demo, "follower", "leader")
    )
    np.testing.assert_array_equal(one_line(ax_d, "distance").get_xdata(), demo.time)
    ref_d = one_line(ax_d, "reference:distance")
    assert ref_d.get_linestyle() == "--"
    np.testing.assert_array_equal(ref_d.get_ydata(), 30.0)  # last sample held, not NaN
    ref_b = one_line(ax_b, "reference:bearing")
    assert ref_b.get_linestyle() == "--"
    bearing = np.asarray(one_line(ax_b, "bearing").get_ydata())
    # Same angle as relative_bearing, modulo whole turns.
    diff = np.mod(bearing - relative_bearing(demo, "follower", "leader") + 180.0, 360.0) - 180.0
    np.testing.assert_allclose(diff[np.isfinite(bearing)], 0.0, atol=1e-9)
    assert "[m]" in ax_d.get_ylabel() and "[deg]" in ax_b.get_ylabel()
    assert ax_b.get_xlabel() == "time [s]"
    for ax in (ax_d, ax_b):
        events = by_gid(ax, "event")
        assert [ln.get_xdata()[0] for ln in events] == [30.0, 90.0]
        assert all(ln.get_linestyle() == ":" for ln in events)
    assert ax_d.get_shared_x_axes().joined(ax_d, ax_b)


def test_bearing_near_north_does_not_jump_across_the_panel() -> None:
    t = np.arange(201) * 0.5
    psi = np.mod(6.0 * np.sin(t / 5.0), 360.0)  # wanders 354° … 6° … 354°
    res = synthetic(psi, ref_psi=0.0)
    ax_b = plots.plot_distance_bearing(res, "follower", "leader").axes[1]
    b = np.asarray(one_line(ax_b, "bearing").get_ydata())
    assert np.nanmax(np.abs(np.diff(b))) < 5.0
    np.testing.assert_allclose(b, 6.0 * np.sin(t / 5.0), atol=1e-6)
    ref = np.asarray(one_line(ax_b, "reference:bearing").get_ydata())
    np.testing.assert_allclose(ref, 0.0)
    fmt = ax_b.yaxis.get_major_formatter()
    assert fmt(-60.0, None) == "300" and fmt(405.0, None) == "45" and fmt(360.0, None) == "360"


@pytest.mark.parametrize("direction", [+1.0, -1.0])
def test_reckless_bearing_change_is_continuous_and_ends_on_its_reference(direction: float) -> None:
    # Ψ: 90° for 30 s, then a reference step to 300°, reached either way round.
    t = np.arange(201) * 0.5
    target = 300.0 if direction > 0 else 300.0 - 360.0
    psi = np.where(t < 30.0, 90.0, 90.0 + (target - 90.0) * np.clip((t - 30.0) / 30.0, 0, 1))
    ref = np.where(t < 30.0, 90.0, 300.0)
    res = synthetic(np.mod(psi, 360.0), ref_psi=ref)
    ax_b = plots.plot_distance_bearing(res, "follower", "leader").axes[1]
    b = np.asarray(one_line(ax_b, "bearing").get_ydata())
    r = np.asarray(one_line(ax_b, "reference:bearing").get_ydata())
    assert np.nanmax(np.abs(np.diff(b))) < 10.0
    assert abs(b[-1] - r[-1]) < 1e-6
    assert abs(b[0] - r[0]) < 1e-6
    assert np.mod(r[-1], 360.0) == pytest.approx(300.0)


def test_phase_shading_follows_the_logged_phases() -> None:
    res = synthetic()  # approach to 20 s, assembly to 50 s, formation to the end
    fig = plots.plot_distance_bearing(res, "follower", "leader")
    for ax in fig.axes:
        assert phase_spans(ax) == [
            ("phase:approach", 0.0, 20.0),
            ("phase:assembly", 20.0, 50.0),
            ("phase:formation", 50.0, 100.0),
        ]
    assert {"approach", "assembly", "formation", "reference"} <= set(legend_texts(fig))
    # Flicker and unknown (−1) samples: one span per run, no span for −1.
    phase = np.full(201, -1)
    phase[10:20] = Phase.ASSEMBLY
    phase[20:22] = Phase.FORMATION
    phase[22:30] = Phase.ASSEMBLY
    spans = phase_spans(plots.plot_error(synthetic(phase=phase), "follower").axes[0])
    assert spans == [
        ("phase:assembly", 5.0, 10.0),
        ("phase:formation", 10.0, 11.0),
        ("phase:assembly", 11.0, 15.0),
    ]


def test_no_phase_patches_without_phases(demo: SimResult) -> None:
    res = synthetic(phase=np.full(201, -1))
    fig = plots.plot_distance_bearing(res, "follower", "leader")
    assert all(phase_spans(ax) == [] for ax in fig.axes)
    assert "approach" not in legend_texts(fig)
    # The real run logs phases: they are shaded.
    spans = phase_spans(plots.plot_speeds(demo).axes[0])
    assert spans and spans[0][0] == "phase:approach"


def test_speeds_and_course_alignment(demo: SimResult) -> None:
    fig = plots.plot_speeds(demo, events=(60.0,))
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    for name in demo.names:
        np.testing.assert_allclose(
            one_line(ax, f"speed:{name}").get_ydata(),
            np.linalg.norm(demo[name].velocity, axis=1),
        )
    assert "[m/s]" in ax.get_ylabel()
    assert len(by_gid(ax, "event")) == 1
    only = plots.plot_speeds(demo, ["follower"]).axes[0]
    assert by_gid(only, "speed:leader") == [] and len(by_gid(only, "speed:follower")) == 1

    ax = plots.plot_course_alignment(demo, "follower", "leader").axes[0]
    f, lead = demo["follower"].velocity, demo["leader"].velocity
    want = np.degrees(np.arctan2(f[:, 1], f[:, 0]) - np.arctan2(lead[:, 1], lead[:, 0]))
    want = np.mod(want + 180.0, 360.0) - 180.0
    got = np.asarray(one_line(ax, "course_alignment").get_ydata())
    ok = np.isfinite(got)
    assert ok.mean() > 0.95
    np.testing.assert_allclose(got[ok], want[ok], atol=1e-9)
    assert one_line(ax, "reference:course_alignment").get_linestyle() == "--"
    assert "[deg]" in ax.get_ylabel()


def test_error_is_on_a_log_axis_with_its_tolerance_and_a_floor() -> None:
    # The follower 3 m outside its slot, drifting in to exactly on it (error 0).
    offset = np.r_[np.linspace(3.0, 0.0, 150), np.zeros(51)]
    res = synthetic(dist=30.0)
    f = res["follower"]
    pos = f.position.copy()
    pos[:, 1] -= offset  # the slot is due west (Ψ = 270°): further west = further off
    res = dataclasses.replace(res, tracks=(res["leader"], dataclasses.replace(f, position=pos)))
    ax = plots.plot_error(res, "follower").axes[0]
    assert ax.get_yscale() == "log"
    y = np.asarray(one_line(ax, "error").get_ydata())
    want = metrics.error_norm(res, "follower")
    ok = np.isfinite(want)
    np.testing.assert_allclose(y[ok], np.maximum(want[ok], plots.ERROR_FLOOR_M), atol=1e-9)
    assert want[ok].min() < 1e-9  # on the slot: the noise floor is drawn, not 1e-12
    assert ax.get_ylim()[0] == plots.ERROR_FLOOR_M and np.nanmin(y) == plots.ERROR_FLOOR_M
    np.testing.assert_allclose(one_line(ax, "tolerance").get_ydata(), 1.5)  # 0.05 · 30 m
    assert "[m]" in ax.get_ylabel() and len(phase_spans(ax)) == 3
    assert ax.get_title()


def test_formation_view_shows_the_follower_in_the_leaders_frame(demo: SimResult) -> None:
    fig = plots.plot_formation_view(demo, "follower", "leader")
    ax, zoom = fig.axes
    assert fig.get_suptitle() and "along track" in ax.get_ylabel()
    # The zoom is centred on the last slot asked for.
    d_last, p_last = demo["follower"].reference[-2, :2]
    centre = (sum(zoom.get_xlim()) / 2, sum(zoom.get_ylim()) / 2)
    want = (d_last * math.sin(math.radians(p_last)), d_last * math.cos(math.radians(p_last)))
    np.testing.assert_allclose(centre, want, atol=1e-9)
    ref = demo["follower"].reference
    slots = {tuple(r) for r in ref[np.all(np.isfinite(ref), axis=1)]}
    marks = [ln for ln in ax.get_lines() if (ln.get_gid() or "").startswith("slot:")]
    circles = [p for p in ax.patches if (p.get_gid() or "").startswith("tolerance:")]
    assert len(marks) == len(circles) == len(slots) >= 1
    # Each slot where D cos Φ at bearing Ψ puts it: x = across (starboard), y = along.
    for mark in marks:
        x, y = float(mark.get_xdata()[0]), float(mark.get_ydata()[0])
        assert any(
            math.isclose(x, d * math.sin(math.radians(p)), abs_tol=1e-9)
            and math.isclose(y, d * math.cos(math.radians(p)), abs_tol=1e-9)
            for d, p, _ in slots
        )
    # The path's end is the follower's last position relative to the leader,
    # rotated into the leader's course (starboard = right of the course).
    path = next(c for c in ax.collections if c.get_gid() == "path")
    end = path.get_segments()[-1][-1]
    rel = demo["follower"].position[-1] - demo["leader"].position[-1]
    v = demo["leader"].velocity[-1]
    c, s = v[0] / math.hypot(v[0], v[1]), v[1] / math.hypot(v[0], v[1])
    np.testing.assert_allclose(end, [-rel[0] * s + rel[1] * c, rel[0] * c + rel[1] * s])


def test_elongated_tracks_are_not_one_thin_line(demo: SimResult) -> None:
    res = synthetic(duration=2000.0, dt=5.0, phase=np.full(401, 2))  # 2 km north, 30 m wide
    ax = plots.plot_tracks(res).axes[0]
    x0, x1 = ax.get_xlim()
    assert ax.get_aspect() == "auto" and (x1 - x0) < 2000.0 / 4
    assert any("not to scale" in t.get_text() for t in ax.texts)
    # A compact run keeps the equal aspect.
    ax = plots.plot_tracks(demo).axes[0]
    assert ax.get_aspect() == 1.0 and not ax.texts


def test_tow_tension_at_both_ends_and_stretch() -> None:
    n = 201
    tow = TowTrack(
        "leader",
        "follower",
        tension_a=np.linspace(0, 100, n),
        tension_b=np.linspace(0, 90, n),
        tension_max=np.linspace(0, 110, n),
        stretch=np.linspace(0, 0.5, n),
        chord=np.full(n, 30.0),
    )
    res = synthetic(tows=(tow,))
    fig = plots.plot_tow(res, events=(40.0,))
    assert len(fig.axes) == 2
    ax_t, ax_s = fig.axes
    np.testing.assert_array_equal(one_line(ax_t, "tension:leader").get_ydata(), tow.tension_a)
    np.testing.assert_array_equal(one_line(ax_t, "tension:follower").get_ydata(), tow.tension_b)
    np.testing.assert_array_equal(one_line(ax_s, "stretch:0").get_ydata(), tow.stretch)
    assert "[N]" in ax_t.get_ylabel() and "[m]" in ax_s.get_ylabel()
    assert len(by_gid(ax_s, "event")) == 1
    with pytest.raises(ValueError, match="no tows"):
        plots.plot_tow(synthetic())


# ---------------------------------------------------------------------------
# Composite figures
# ---------------------------------------------------------------------------


def test_summary_layout(demo: SimResult) -> None:
    fig = plots.plot_summary(demo, "follower", "leader", events=(45.0,), every_s=20.0, title="S")
    assert len(fig.axes) == 5
    pos, *timed = fig.axes
    assert pos.get_aspect() == 1.0
    assert len(connectors(pos).get_segments()) == math.floor(120.0 / 20.0) + 1
    fig.draw_without_rendering()  # constrained layout places the axes at draw time
    heights = [a.get_position().height for a in fig.axes]
    assert heights[0] > 2.0 * max(heights[1:])
    for a in timed:
        assert a.get_shared_x_axes().joined(timed[0], a)
        assert phase_spans(a), "phases shaded on every time panel"
        assert len(by_gid(a, "event")) == 1
        assert "[" in a.get_ylabel()
    assert [a.get_xlabel() for a in timed] == ["", "", "", "time [s]"]
    ax_d, ax_b, ax_s, ax_c = timed
    assert by_gid(ax_d, "distance") and by_gid(ax_b, "bearing")
    assert by_gid(ax_s, "speed:leader") and by_gid(ax_s, "speed:follower")
    assert by_gid(ax_c, "course_alignment")
    assert fig.get_suptitle() == "S"


def test_variants_overlay_one_leader_and_one_follower_per_variant() -> None:
    runs = {f"seed {s}": build_demo(s).run(60.0) for s in (1, 2, 3)}
    fig = plots.plot_variants(runs, "follower", "leader", every_s=15.0, title="gains")
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    assert len(by_gid(ax, "track:leader")) == 1
    colours = set()
    for label, res in runs.items():
        line = one_line(ax, f"track:follower:{label}")
        np.testing.assert_array_equal(line.get_xdata(), res["follower"].position[:, 1])
        assert line.get_label() == label
        colours.add(line.get_color())
    assert len(colours) == 3 and "tab:blue" not in colours
    assert len(connectors(ax).get_segments()) == 3 * (math.floor(60.0 / 15.0) + 1)
    assert set(runs) <= set(legend_texts(fig))
    with pytest.raises(ValueError):
        plots.plot_variants({}, "follower", "leader")


def test_side_by_side_panels_and_a_shared_distance_panel() -> None:
    runs = {"with avoidance": synthetic(dist=30.0), "without": synthetic(dist=20.0)}
    fig = plots.plot_side_by_side(runs, "follower", "leader", every_s=10.0, title="UAV")
    assert len(fig.axes) == 3
    ax_dist, left, right = fig.axes
    assert [left.get_title(), right.get_title()] == list(runs)
    assert left.get_shared_y_axes().joined(left, right)
    for ax in (left, right):
        assert len(connectors(ax).get_segments()) == 11
        assert ax.get_aspect() == 1.0
    for label, res in runs.items():
        np.testing.assert_allclose(
            one_line(ax_dist, f"distance:{label}").get_ydata(),
            distance(res, "follower", "leader"),
        )
        assert one_line(ax_dist, f"reference:distance:{label}").get_linestyle() == "--"
    assert ax_dist.get_xlabel() == "time [s]" and "[m]" in ax_dist.get_ylabel()


# ---------------------------------------------------------------------------
# Saving
# ---------------------------------------------------------------------------


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def test_save_writes_a_png_of_figsize_times_dpi(tmp_path: Path) -> None:
    fig = plots.plot_error(synthetic(), "follower")
    out = plots.save(fig, tmp_path / "new" / "dir" / "err.png")
    assert out == tmp_path / "new" / "dir" / "err.png"
    assert out.stat().st_size > 1000
    w, h = fig.get_size_inches()
    assert png_size(out) == (round(w * 150), round(h * 150))
    small = plots.save(fig, tmp_path / "small.png", dpi=50)
    assert png_size(small) == (round(w * 50), round(h * 50))


def test_warm_up_draws_in_memory_and_leaves_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    plots.warm_up()
    assert list(tmp_path.iterdir()) == []
