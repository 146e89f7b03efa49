"""Report figures in the style of the paper (Figs. 4–7), drawn headless.

Every function builds a :class:`matplotlib.figure.Figure` directly (the
object API; :mod:`matplotlib.pyplot` is never imported, so nothing needs a
display and no figure is kept alive by a global registry) and returns it;
:func:`save` writes it as a PNG at 150 dpi.

Conventions, as in the paper:

* position panels are north-up, east-right (east on the x axis, north on the
  y axis), equal aspect, metres; the leader is blue, followers orange, green,
  red, …; gray lines join simultaneous samples every ``every_s`` seconds and
  small squares in each track's colour mark those samples; an open circle
  marks each track's start and a filled diamond its end;
* time panels share one time axis [s]; the follower's approach / assembly /
  formation phases (:class:`~flexfollow.guidance.Phase`) are shaded in light
  red / yellow / green; the formation reference is a black dashed line;
  events (e.g. the leader's leg changes) are vertical dotted lines;
* the bearing Ψ [deg] is unwrapped into a continuous curve and shifted by
  whole turns to lie on its reference, so a bearing near 0°/360° does not
  jump across the panel; tick labels are shown modulo 360°.

Artists carry a ``gid`` (``track:<name>``, ``samples:<name>``,
``start:<name>``, ``end:<name>``, ``connectors``, ``phase:<phase>``,
``event``, ``reference:distance``, ``reference:bearing``, …) so that tests
and callers can find them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch
from matplotlib.ticker import FuncFormatter, MaxNLocator

from flexfollow._checks import FloatArray
from flexfollow.angles import wrap_deg
from flexfollow.guidance import Phase
from flexfollow.sim.world import SimResult, distance, relative_bearing

__all__ = [
    "DPI",
    "ERROR_FLOOR_M",
    "plot_course_alignment",
    "plot_distance_bearing",
    "plot_error",
    "plot_formation_view",
    "plot_side_by_side",
    "plot_speeds",
    "plot_summary",
    "plot_tow",
    "plot_tracks",
    "plot_variants",
    "save",
]

DPI = 150
"""Resolution of :func:`save` [dots per inch]."""

_LEADER_COLOURS = ("tab:blue", "navy", "tab:cyan")
_FOLLOWER_COLOURS = (
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:gray",
)
_CONNECTOR_COLOUR = "0.65"
_REFERENCE_STYLE: dict[str, Any] = {"color": "black", "linestyle": "--", "linewidth": 1.1}
_PHASE_COLOURS = {
    Phase.APPROACH: "#f9d3d3",
    Phase.ASSEMBLY: "#fcefb4",
    Phase.FORMATION: "#d3efd3",
}
_MIN_BEARING_DISTANCE = 0.5
"""Below this separation [m] the bearing is undefined and not drawn."""
_MIN_COURSE_SPEED = 0.05
"""Below this speed [m/s] the course over ground is undefined and not drawn."""


# ----------------------------------------------------------------------------
# Shared helpers
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Path:
    """One track to draw in a position panel."""

    key: str
    label: str
    colour: str
    time: FloatArray
    north: FloatArray
    east: FloatArray


def _new_figure(
    width: float, height: float, *, margins: tuple[float, float, float, float] | None = None
) -> Figure:
    """A figure with constrained layout, or with fixed ``margins`` (left, right,
    top, bottom) [inches] — about half the drawing time, for the figures every
    run writes."""
    if margins is None:
        return Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    fig = Figure(figsize=(width, height), dpi=DPI)
    left, right, top, bottom = margins
    fig.subplots_adjust(
        left=left / width, right=1.0 - right / width, top=1.0 - top / height,
        bottom=bottom / height, hspace=0.12,
    )  # fmt: skip
    return fig


def _root_figure(ax: Axes) -> Figure:
    fig = ax.get_figure(root=True)
    if fig is None:  # pragma: no cover - an Axes always belongs to a figure
        raise ValueError("the axes do not belong to a figure")
    return fig


def _colours(result: SimResult, names: Sequence[str]) -> dict[str, str]:
    """Leaders (bodies that follow nobody) blue first; followers orange, green, …"""
    out: dict[str, str] = {}
    n_lead = n_follow = 0
    for name in names:
        if result[name].leader is None:
            out[name] = _LEADER_COLOURS[n_lead % len(_LEADER_COLOURS)]
            n_lead += 1
        else:
            out[name] = _FOLLOWER_COLOURS[n_follow % len(_FOLLOWER_COLOURS)]
            n_follow += 1
    return out


def _path(result: SimResult, name: str, label: str, colour: str, key: str | None = None) -> _Path:
    p = result[name].position
    return _Path(key or name, label, colour, result.time, p[:, 0], p[:, 1])


def _check_every(every_s: float) -> float:
    if not (math.isfinite(every_s) and every_s > 0.0):
        raise ValueError(f"every_s must be a positive number of seconds, got {every_s!r}")
    return float(every_s)


def _sample_times(t0: float, t1: float, every_s: float) -> FloatArray:
    """t0, t0 + every_s, … up to t1: floor((t1 - t0) / every_s) + 1 times."""
    n = math.floor((t1 - t0) / every_s + 1e-9) + 1
    out: FloatArray = t0 + every_s * np.arange(max(n, 0), dtype=np.float64)
    return out


def _indices(time: FloatArray, times: FloatArray) -> np.ndarray:
    """Index of the first sample at or after each of ``times``."""
    idx = np.searchsorted(time, times - 1e-9)
    return np.clip(idx, 0, time.size - 1)


def _ends(mask: np.ndarray) -> tuple[int, int] | None:
    ok = np.flatnonzero(mask)
    return None if ok.size == 0 else (int(ok[0]), int(ok[-1]))


def _draw_paths(
    ax: Axes, paths: Sequence[_Path], pairs: Sequence[tuple[int, int]], every_s: float
) -> list[Artist]:
    """Draw tracks, their time-sync squares and connectors; return legend handles."""
    handles: list[Artist] = []
    if paths:
        t0 = max(float(p.time[0]) for p in paths)
        t1 = min(float(p.time[-1]) for p in paths)
        times = _sample_times(t0, t1, every_s)
    else:
        times = np.zeros(0)
    sample_idx = [_indices(p.time, times) for p in paths]
    for p, idx in zip(paths, sample_idx, strict=True):
        (line,) = ax.plot(p.east, p.north, color=p.colour, lw=1.6, label=p.label, zorder=3)
        line.set_gid(f"track:{p.key}")
        handles.append(line)
        (sq,) = ax.plot(
            p.east[idx], p.north[idx], ls="none", marker="s", ms=3.2, color=p.colour, zorder=4
        )
        sq.set_gid(f"samples:{p.key}")
        ends = _ends(np.isfinite(p.east) & np.isfinite(p.north))
        if ends is not None:
            i0, i1 = ends
            (start,) = ax.plot(
                p.east[i0],
                p.north[i0],
                ls="none",
                marker="o",
                ms=7,
                mfc="white",
                mec=p.colour,
                mew=1.6,
                zorder=5,
            )
            start.set_gid(f"start:{p.key}")
            (end,) = ax.plot(
                p.east[i1],
                p.north[i1],
                ls="none",
                marker="D",
                ms=6,
                color=p.colour,
                mec="black",
                mew=0.6,
                zorder=5,
            )
            end.set_gid(f"end:{p.key}")
    segments = []
    for a, b in pairs:
        pa, pb = paths[a], paths[b]
        for ia, ib in zip(sample_idx[a], sample_idx[b], strict=True):
            seg = np.array([[pa.east[ia], pa.north[ia]], [pb.east[ib], pb.north[ib]]])
            if np.isfinite(seg).all():
                segments.append(seg)
    if pairs:
        lc = LineCollection(segments, colors=_CONNECTOR_COLOUR, linewidths=0.7, zorder=2)
        lc.set_gid("connectors")
        ax.add_collection(lc, autolim=False)
        handles.append(
            Line2D(
                [],
                [],
                color=_CONNECTOR_COLOUR,
                lw=0.7,
                marker="s",
                ms=3.2,
                mfc="0.35",
                mec="0.35",
                label=f"same time (every {every_s:g} s)",
            )
        )
    handles.append(
        Line2D([], [], ls="none", marker="o", ms=7, mfc="white", mec="0.3", label="start")
    )
    handles.append(Line2D([], [], ls="none", marker="D", ms=6, color="0.3", label="end"))
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, color="0.9", lw=0.6)
    ax.margins(0.05)
    return handles


ELONGATED = 6.0
"""Track extent ratio (long side / short side) beyond which a position panel
drops the equal aspect: a 5 km straight run 40 m wide would be one thin line."""


def _fit_elongated(ax: Axes, paths: Sequence[_Path]) -> None:
    """Stretch the short axis of an elongated track (the panel says so)."""
    east = np.concatenate([p.east for p in paths]) if paths else np.zeros(0)
    north = np.concatenate([p.north for p in paths]) if paths else np.zeros(0)
    ok = np.isfinite(east) & np.isfinite(north)
    if not ok.any():
        return
    w = float(np.ptp(east[ok]))
    h = float(np.ptp(north[ok]))
    long_, short = max(w, h), max(min(w, h), 1.0)
    if long_ / short <= ELONGATED:
        return
    ax.set_aspect("auto")
    pad = 0.08 * max(short, long_ / ELONGATED)
    mid_e, mid_n = (
        0.5 * (east[ok].max() + east[ok].min()),
        0.5 * (north[ok].max() + north[ok].min()),
    )
    half = 0.5 * max(short, long_ / ELONGATED) + pad
    if w >= h:
        ax.set_ylim(mid_n - half, mid_n + half)
    else:
        ax.set_xlim(mid_e - half, mid_e + half)
    ax.text(
        0.01, 0.01, "not to scale: the short axis is stretched",
        transform=ax.transAxes, fontsize="x-small", color="0.35", va="bottom",
    )  # fmt: skip


def _pairs_for(result: SimResult, names: Sequence[str]) -> list[tuple[int, int]]:
    """Connect each follower to its leader when both are drawn; else neighbours."""
    pairs = [
        (i, names.index(lead))
        for i, n in enumerate(names)
        if (lead := result[n].leader) is not None and lead in names
    ]
    if not pairs and len(names) > 1:
        pairs = [(i, i + 1) for i in range(len(names) - 1)]
    return pairs


def _runs(values: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of each run of equal consecutive values (stop exclusive)."""
    if values.size == 0:
        return []
    change = np.flatnonzero(values[1:] != values[:-1]) + 1
    starts = np.concatenate(([0], change))
    stops = np.concatenate((change, [values.size]))
    return [(int(s), int(e)) for s, e in zip(starts, stops, strict=True)]


def _shade_phases(ax: Axes, time: FloatArray, phase: np.ndarray) -> set[Phase]:
    """Shade each run of a known phase (one span per run, full axis height;
    one :class:`~matplotlib.collections.PolyCollection` per phase, gid
    ``phase:<name>``, so a run that flickers between phases stays cheap to
    draw); return the phases drawn."""
    spans: dict[Phase, list[tuple[float, float]]] = {}
    valid = {int(p) for p in Phase}
    last = time.size - 1
    for s, e in _runs(np.asarray(phase)):
        code = int(phase[s])
        if code not in valid:
            continue
        t0, t1 = float(time[s]), float(time[min(e, last)])
        spans.setdefault(Phase(code), []).append((t0, t1 - t0))
    for p, ranges in spans.items():
        coll = ax.broken_barh(
            ranges, (0.0, 1.0), transform=ax.get_xaxis_transform(),
            facecolors=_PHASE_COLOURS[p], linewidths=0, zorder=0,
        )  # fmt: skip
        coll.set_gid(f"phase:{p.name.lower()}")
    return set(spans)


def _phase_handles(present: Iterable[Phase]) -> list[Artist]:
    return [
        Patch(facecolor=_PHASE_COLOURS[p], edgecolor="0.7", lw=0.5, label=p.name.lower())
        for p in sorted(present)
    ]


def _draw_events(ax: Axes, events: Sequence[float]) -> None:
    for t in events:
        line = ax.axvline(float(t), color="black", ls=":", lw=1.0, zorder=2.5)
        line.set_gid("event")


def _event_handles(events: Sequence[float]) -> list[Artist]:
    return [Line2D([], [], color="black", ls=":", lw=1.0, label="event")] if events else []


def _time_axis(ax: Axes, time: FloatArray, *, bottom: bool = True) -> None:
    ax.grid(True, color="0.88", lw=0.6)
    if time.size > 1:
        ax.set_xlim(float(time[0]), float(time[-1]))
    if bottom:
        ax.set_xlabel("time [s]")
    else:
        ax.tick_params(labelbottom=False)


def _finish_legend(fig: Figure, own: bool, ax: Axes, handles: Sequence[Artist]) -> None:
    """Figure legend beneath the panels (own figure), else a legend on ``ax``."""
    if not handles:
        return
    if own:
        fig.legend(
            handles=list(handles),
            loc="outside lower center" if fig.get_layout_engine() else "lower center",
            ncols=len(handles) if len(handles) <= 8 else math.ceil(len(handles) / 2),
            fontsize="small",
            frameon=False,
        )
    else:
        ax.legend(handles=list(handles), loc="upper right", fontsize="small", framealpha=0.85)


def _ffill(values: FloatArray) -> FloatArray:
    """Forward-fill NaNs (the last sample carries no controller output)."""
    values = np.asarray(values, dtype=np.float64)
    idx = np.where(np.isfinite(values), np.arange(values.size), -1)
    np.maximum.accumulate(idx, out=idx)
    out: FloatArray = np.where(idx >= 0, values[np.maximum(idx, 0)], np.nan)
    return out


def _wrap180(deg: FloatArray) -> FloatArray:
    out: FloatArray = wrap_deg(deg)  # (−180, 180], the one primitive
    return out


def _bearing_curves(bearing: FloatArray, reference: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Bearing and reference [deg] made continuous and laid on each other.

    The bearing is unwrapped over each run of finite samples and shifted by
    whole turns to lie on its reference (or, without one, into [0, 360));
    each constant stretch of the reference is then shifted by whole turns to
    lie on the bearing over the second half of the stretch, where the
    follower has settled. The curves keep their meaning modulo 360°.
    """
    b_out = np.full_like(bearing, np.nan)
    finite = np.isfinite(bearing)
    for s, e in _runs(finite):
        if not finite[s]:
            continue
        run = np.unwrap(bearing[s:e], period=360.0)
        r = reference[s:e]
        ok = np.isfinite(r)
        if ok.any():
            shift = 360.0 * np.round(float(np.median(r[ok] - run[ok])) / 360.0)
        else:
            shift = -360.0 * math.floor(float(np.median(run)) / 360.0)
        b_out[s:e] = run + shift
    r_out = np.array(reference, dtype=np.float64)
    for s, e in _runs(r_out):
        if not math.isfinite(r_out[s]):
            continue
        half = b_out[s + (e - s) // 2 : e]
        half = half[np.isfinite(half)]
        if half.size:
            r_out[s:e] += 360.0 * np.round(float(np.median(half) - r_out[s]) / 360.0)
    return b_out, r_out


def _degree_axis(ax: Axes, *, modulo: bool) -> None:
    ax.yaxis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 1.5, 2, 3, 4.5, 5, 6, 9, 10]))
    if modulo:
        ax.yaxis.set_major_formatter(FuncFormatter(_degrees_label))


def _degrees_label(value: float, _pos: int | None = None) -> str:
    """Tick label of an unwrapped angle: as is within [0, 360], else modulo 360."""
    shown = value if -1e-9 <= value <= 360.0 + 1e-9 else value % 360.0
    return f"{round(shown, 6):g}"


def _speed(velocity: FloatArray) -> FloatArray:
    out: FloatArray = np.linalg.norm(velocity, axis=1)
    return out


def _course_deg(velocity: FloatArray) -> FloatArray:
    c: FloatArray = np.degrees(np.arctan2(velocity[:, 1], velocity[:, 0]))
    c[np.hypot(velocity[:, 0], velocity[:, 1]) < _MIN_COURSE_SPEED] = np.nan
    return c


def _course_alignment(result: SimResult, follower: str, leader: str) -> FloatArray:
    return _wrap180(_course_deg(result[follower].velocity) - _course_deg(result[leader].velocity))


def _draw_distance(ax: Axes, result: SimResult, follower: str, leader: str, colour: str) -> None:
    t = result.time
    (line,) = ax.plot(t, distance(result, follower, leader), color=colour, lw=1.4)
    line.set_gid("distance")
    (ref,) = ax.plot(
        t, _ffill(result[follower].reference[:, 0]), drawstyle="steps-post", **_REFERENCE_STYLE
    )
    ref.set_gid("reference:distance")
    ax.set_ylabel("distance D [m]")


def _draw_bearing(ax: Axes, result: SimResult, follower: str, leader: str, colour: str) -> None:
    t = result.time
    bearing = relative_bearing(result, follower, leader)
    bearing[distance(result, follower, leader, horizontal=True) < _MIN_BEARING_DISTANCE] = np.nan
    b, r = _bearing_curves(bearing, _ffill(result[follower].reference[:, 1]))
    (line,) = ax.plot(t, b, color=colour, lw=1.4)
    line.set_gid("bearing")
    (ref,) = ax.plot(t, r, drawstyle="steps-post", **_REFERENCE_STYLE)
    ref.set_gid("reference:bearing")
    ax.set_ylabel("bearing Ψ [deg]")
    _degree_axis(ax, modulo=True)


def _draw_speeds(
    ax: Axes, result: SimResult, names: Sequence[str], colours: dict[str, str]
) -> None:
    for name in names:
        (line,) = ax.plot(result.time, _speed(result[name].velocity), color=colours[name], lw=1.4)
        line.set_gid(f"speed:{name}")
        line.set_label(name)
    ax.set_ylabel("speed [m/s]")


def _draw_alignment(ax: Axes, result: SimResult, follower: str, leader: str, colour: str) -> None:
    (line,) = ax.plot(
        result.time, _course_alignment(result, follower, leader), color=colour, lw=1.4
    )
    line.set_gid("course_alignment")
    zero = ax.axhline(0.0, **_REFERENCE_STYLE)
    zero.set_gid("reference:course_alignment")
    ax.set_ylabel("course align. [deg]")
    _degree_axis(ax, modulo=False)


def _line_handle(colour: str, label: str) -> Artist:
    return Line2D([], [], color=colour, lw=1.6, label=label)


def _reference_handle(label: str = "reference") -> Artist:
    return Line2D([], [], label=label, **_REFERENCE_STYLE)


def _follower_phase(result: SimResult, names: Sequence[str]) -> str | None:
    """The first of ``names`` with a logged phase (the one to shade), if any."""
    for name in names:
        if (np.asarray(result[name].phase) >= 0).any():
            return name
    return None


# ----------------------------------------------------------------------------
# Public figures
# ----------------------------------------------------------------------------


def plot_tracks(
    result: SimResult,
    *,
    names: Sequence[str] | None = None,
    every_s: float = 30.0,
    ax: Axes | None = None,
    title: str | None = None,
) -> Figure:
    """Position tracks, north up and east right, equal aspect [m].

    Each body's track in its colour (leaders blue, followers orange, green,
    …), an open circle at its start and a diamond at its end; gray lines
    join each follower to its leader (or, when no drawn body follows another,
    consecutive bodies) at the same instant every ``every_s`` seconds, with
    small squares at both ends. Draws into ``ax`` if given.
    """
    every_s = _check_every(every_s)
    names = list(result.names if names is None else names)
    for n in names:
        result[n]  # KeyError naming the bodies if unknown
    colours = _colours(result, names)
    if ax is None:
        fig = _new_figure(7.0, 7.0)
        ax = fig.add_subplot()
    else:
        fig = _root_figure(ax)
    paths = [_path(result, n, n, colours[n]) for n in names]
    handles = _draw_paths(ax, paths, _pairs_for(result, names), every_s)
    ax.legend(handles=handles, loc="best", fontsize="small", framealpha=0.85)
    _fit_elongated(ax, paths)
    ax.set_title(title or "tracks (north up)")
    return fig


def plot_distance_bearing(
    result: SimResult,
    follower: str,
    leader: str,
    *,
    events: Sequence[float] = (),
    ax: Sequence[Axes] | None = None,
) -> Figure:
    """Distance [m] and bearing Ψ [deg] from ``leader`` to ``follower`` against
    the follower's reference (black dashed), on two stacked axes.

    The bearing is relative to the leader's course over ground, unwrapped to
    lie on its reference (tick labels modulo 360°) and not drawn within
    0.5 m of the leader. The follower's phases are shaded; ``events`` [s]
    are dotted vertical lines. ``ax``: two axes (distance, bearing) to draw
    into instead of a new figure.
    """
    colour = _FOLLOWER_COLOURS[0]
    own = ax is None
    if ax is None:
        fig = _new_figure(8.0, 5.6)
        ax_d = fig.add_subplot(2, 1, 1)
        ax_b = fig.add_subplot(2, 1, 2, sharex=ax_d)
    else:
        if len(ax) != 2:
            raise ValueError(f"ax must be two axes (distance, bearing), got {len(ax)}")
        ax_d, ax_b = ax
        fig = _root_figure(ax_d)
    _draw_distance(ax_d, result, follower, leader, colour)
    _draw_bearing(ax_b, result, follower, leader, colour)
    present: set[Phase] = set()
    for a in (ax_d, ax_b):
        present |= _shade_phases(a, result.time, result[follower].phase)
        _draw_events(a, events)
    _time_axis(ax_d, result.time, bottom=False)
    _time_axis(ax_b, result.time)
    handles = [
        _line_handle(colour, f"{follower} from {leader}"),
        _reference_handle(),
        *_phase_handles(present),
        *_event_handles(events),
    ]
    _finish_legend(fig, own, ax_d, handles)
    if own:
        fig.suptitle(f"{follower}: distance and bearing from {leader}")
    return fig


def plot_speeds(
    result: SimResult, names: Sequence[str] | None = None, *, events: Sequence[float] = ()
) -> Figure:
    """Speed over ground [m/s] of each body against time, in the track colours;
    the phases of the first named follower shaded, ``events`` dotted."""
    names = list(result.names if names is None else names)
    colours = _colours(result, names)
    fig = _new_figure(8.0, 3.4)
    ax = fig.add_subplot()
    _draw_speeds(ax, result, names, colours)
    shade = _follower_phase(result, names)
    present = _shade_phases(ax, result.time, result[shade].phase) if shade else set()
    _draw_events(ax, events)
    _time_axis(ax, result.time)
    handles = [
        *(_line_handle(colours[n], n) for n in names),
        *_phase_handles(present),
        *_event_handles(events),
    ]
    _finish_legend(fig, True, ax, handles)
    ax.set_title("speed over ground")
    return fig


def plot_course_alignment(
    result: SimResult, follower: str, leader: str, *, events: Sequence[float] = ()
) -> Figure:
    """Course alignment: follower course − leader course over ground [deg],
    wrapped to (−180, 180], with 0 (parallel courses) dashed; phases shaded,
    ``events`` dotted. Undefined (not drawn) below 0.05 m/s."""
    colour = _FOLLOWER_COLOURS[0]
    fig = _new_figure(8.0, 3.4)
    ax = fig.add_subplot()
    _draw_alignment(ax, result, follower, leader, colour)
    present = _shade_phases(ax, result.time, result[follower].phase)
    _draw_events(ax, events)
    _time_axis(ax, result.time)
    handles = [
        _line_handle(colour, f"{follower} − {leader}"),
        _reference_handle("parallel"),
        *_phase_handles(present),
        *_event_handles(events),
    ]
    _finish_legend(fig, True, ax, handles)
    ax.set_title(f"course alignment: {follower} − {leader}")
    return fig


def plot_summary(
    result: SimResult,
    follower: str,
    leader: str,
    *,
    events: Sequence[float] = (),
    every_s: float = 30.0,
    title: str | None = None,
) -> Figure:
    """The paper's Fig. 5/6 layout: a tall position panel (leader and follower
    tracks with time-sync connectors) on top; beneath it, on one time axis,
    distance and bearing against their references, the two speeds and the
    course alignment, with the follower's phases shaded and ``events`` dotted."""
    every_s = _check_every(every_s)
    colours = {leader: _LEADER_COLOURS[0], follower: _FOLLOWER_COLOURS[0]}
    fig = _new_figure(8.0, 14.0, margins=(0.9, 0.2, 0.45, 0.75))
    gs = fig.add_gridspec(5, 1, height_ratios=[3.4, 1.0, 1.0, 1.0, 1.0])
    ax_pos = fig.add_subplot(gs[0])
    ax_d = fig.add_subplot(gs[1])
    time_axes = [ax_d, *(fig.add_subplot(gs[i], sharex=ax_d) for i in range(2, 5))]
    _, ax_b, ax_s, ax_c = time_axes
    paths = [_path(result, n, n, colours[n]) for n in (leader, follower)]
    handles = _draw_paths(ax_pos, paths, [(1, 0)], every_s)
    ax_pos.legend(handles=handles, loc="best", fontsize="small", framealpha=0.85)
    _fit_elongated(ax_pos, paths)
    _draw_distance(ax_d, result, follower, leader, colours[follower])
    _draw_bearing(ax_b, result, follower, leader, colours[follower])
    _draw_speeds(ax_s, result, [leader, follower], colours)
    _draw_alignment(ax_c, result, follower, leader, colours[follower])
    present: set[Phase] = set()
    for i, a in enumerate(time_axes):
        present |= _shade_phases(a, result.time, result[follower].phase)
        _draw_events(a, events)
        _time_axis(a, result.time, bottom=i == len(time_axes) - 1)
    legend = [
        _line_handle(colours[leader], leader),
        _line_handle(colours[follower], follower),
        _reference_handle(),
        *_phase_handles(present),
        *_event_handles(events),
    ]
    _finish_legend(fig, True, ax_d, legend)
    fig.suptitle(title or f"{follower} following {leader}")
    return fig


def plot_variants(
    results: Mapping[str, SimResult],
    follower: str,
    leader: str,
    *,
    every_s: float = 30.0,
    title: str | None = None,
) -> Figure:
    """The paper's Fig. 4 overlay: the leader's track once (from the first
    run; the variants are meant to share it) and the follower's track of each
    run in its own colour, labelled with the variant name; gray lines join
    the leader to each follower at the same instant every ``every_s`` s."""
    every_s = _check_every(every_s)
    if not results:
        raise ValueError("plot_variants needs at least one result")
    first = next(iter(results.values()))
    paths = [_path(first, leader, leader, _LEADER_COLOURS[0])]
    for i, (label, res) in enumerate(results.items()):
        colour = _FOLLOWER_COLOURS[i % len(_FOLLOWER_COLOURS)]
        paths.append(_path(res, follower, label, colour, key=f"{follower}:{label}"))
    fig = _new_figure(8.0, 8.0)
    ax = fig.add_subplot()
    handles = _draw_paths(ax, paths, [(i, 0) for i in range(1, len(paths))], every_s)
    ax.legend(handles=handles, loc="best", fontsize="small", framealpha=0.85)
    _fit_elongated(ax, paths)
    ax.set_title(title or f"{follower} in each variant, following {leader}")
    return fig


def plot_side_by_side(
    results: Mapping[str, SimResult],
    follower: str,
    leader: str,
    *,
    every_s: float = 10.0,
    title: str | None = None,
) -> Figure:
    """The paper's Fig. 7 layout: one position panel per run side by side
    (same north range and scale; leader blue, the run's follower in the run's
    colour, time-sync connectors every ``every_s`` s), titled with the run
    names, and beneath them one distance-vs-time panel with every run (its
    reference dashed in the run's colour)."""
    every_s = _check_every(every_s)
    if not results:
        raise ValueError("plot_side_by_side needs at least one result")
    n = len(results)
    fig = _new_figure(max(4.2 * n, 7.0), 9.5)
    gs = fig.add_gridspec(2, n, height_ratios=[2.3, 1.0])
    ax_dist = fig.add_subplot(gs[1, :])
    first: Axes | None = None
    t_max = 0.0
    for i, (label, res) in enumerate(results.items()):
        colour = _FOLLOWER_COLOURS[i % len(_FOLLOWER_COLOURS)]
        ax = fig.add_subplot(gs[0, i], sharey=first)
        first = first or ax
        paths = [
            _path(res, leader, leader, _LEADER_COLOURS[0]),
            _path(res, follower, follower, colour),
        ]
        handles = _draw_paths(ax, paths, [(1, 0)], every_s)
        ax.legend(handles=handles, loc="best", fontsize="x-small", framealpha=0.85)
        ax.set_title(label)
        if i:
            ax.set_ylabel("")
        (line,) = ax_dist.plot(
            res.time, distance(res, follower, leader), color=colour, lw=1.4, label=label
        )
        line.set_gid(f"distance:{label}")
        (ref,) = ax_dist.plot(
            res.time,
            _ffill(res[follower].reference[:, 0]),
            drawstyle="steps-post",
            color=colour,
            ls="--",
            lw=1.0,
            alpha=0.8,
        )
        ref.set_gid(f"reference:distance:{label}")
        t_max = max(t_max, float(res.time[-1]))
    ax_dist.set_ylabel("distance D [m]")
    ax_dist.set_xlabel("time [s]")
    ax_dist.set_xlim(0.0, t_max)
    ax_dist.grid(True, color="0.88", lw=0.6)
    ax_dist.legend(
        handles=[
            *ax_dist.get_lines()[::2],
            Line2D([], [], color="0.35", ls="--", lw=1.0, label="reference (run colour)"),
        ],
        loc="best",
        fontsize="small",
        framealpha=0.85,
    )
    fig.suptitle(title or f"{follower} following {leader}, one panel per run")
    return fig


def plot_tow(
    result: SimResult, *, events: Sequence[float] = (), title: str | None = None
) -> Figure:
    """Each tow's cable tension at both ends (and the largest segment tension,
    thin dotted) [N] and total stretch [m] against time; ``events`` dotted."""
    if not result.tows:
        raise ValueError("the result has no tows")
    fig = _new_figure(8.0, 5.6)
    ax_t = fig.add_subplot(2, 1, 1)
    ax_s = fig.add_subplot(2, 1, 2, sharex=ax_t)
    t = result.time
    many = len(result.tows) > 1
    palette = (*_LEADER_COLOURS[:1], *_FOLLOWER_COLOURS)
    for j, tow in enumerate(result.tows):
        prefix = f"{tow.a}–{tow.b}: " if many else ""
        ca = palette[(2 * j) % len(palette)]
        cb = palette[(2 * j + 1) % len(palette)]
        for values, colour, label, gid in (
            (tow.tension_a, ca, f"{prefix}{tow.a} end", f"tension:{tow.a}"),
            (tow.tension_b, cb, f"{prefix}{tow.b} end", f"tension:{tow.b}"),
        ):
            (line,) = ax_t.plot(t, values, color=colour, lw=1.3, label=label)
            line.set_gid(gid)
        (mx,) = ax_t.plot(
            t, tow.tension_max, color="0.4", ls=":", lw=0.9, label=f"{prefix}largest segment"
        )
        mx.set_gid(f"tension_max:{j}")
        (st,) = ax_s.plot(
            t, tow.stretch, color=ca if many else "tab:purple", lw=1.3, label=f"{tow.a}–{tow.b}"
        )
        st.set_gid(f"stretch:{j}")
    ax_t.set_ylabel("tension [N]")
    ax_s.set_ylabel("stretch [m]")
    for a in (ax_t, ax_s):
        _draw_events(a, events)
    _time_axis(ax_t, t, bottom=False)
    _time_axis(ax_s, t)
    ax_t.legend(loc="upper right", fontsize="small", framealpha=0.85)
    if many:
        ax_s.legend(loc="upper right", fontsize="small", framealpha=0.85)
    if events:
        _finish_legend(fig, True, ax_t, _event_handles(events))
    names = ", ".join(f"{tw.a}–{tw.b}" for tw in result.tows)
    fig.suptitle(title or f"tow {names}: tension and stretch")
    return fig


_MAX_PATH_POINTS = 20_000
"""Most points of the time-coloured path of :func:`plot_formation_view`."""

ERROR_FLOOR_M = 1e-3
"""Smallest formation error drawn on the log axis of :func:`plot_error` [m]:
smaller values (numerical noise of an exact follower) are drawn at the floor."""


def plot_error(
    result: SimResult,
    follower: str,
    *,
    leader: str | None = None,
    eps: float | None = None,
    title: str | None = None,
) -> Figure:
    """The follower's formation error against time on a log axis, with its
    tolerance ε_f (dashed) and phases shaded.

    The error is the one the metrics count (:func:`flexfollow.metrics.error_norm`,
    from the true leader state; horizontal for a planar follower); values
    below :data:`ERROR_FLOOR_M` are drawn at the floor (the axis starts
    there), so numerical noise of 1e-12 m does not stretch the axis over
    ten decades. Samples without a reference are gaps.
    """
    from flexfollow import metrics

    track = result[follower]
    err = metrics.error_norm(result, follower, leader=leader)
    tol = metrics.tolerance_series(result, follower, eps)
    shown = np.where(np.isfinite(err), np.maximum(err, ERROR_FLOOR_M), np.nan)
    fig = _new_figure(8.0, 3.6, margins=(0.9, 0.2, 0.35, 0.95))
    ax = fig.add_subplot()
    colour = _FOLLOWER_COLOURS[0]
    (line,) = ax.plot(result.time, shown, color=colour, lw=1.4)
    line.set_gid("error")
    (tl,) = ax.plot(result.time, tol, **_REFERENCE_STYLE)
    tl.set_gid("tolerance")
    ax.set_yscale("log")
    top = np.nanmax(np.r_[shown, tol, 10 * ERROR_FLOOR_M])
    ax.set_ylim(ERROR_FLOOR_M, 2.0 * float(top))
    parts = "horizontal" if track.planar else "3-D"
    ax.set_ylabel(f"formation error ({parts}) [m]")
    present = _shade_phases(ax, result.time, track.phase)
    _time_axis(ax, result.time)
    handles = [
        _line_handle(colour, f"{follower} error"),
        Line2D([], [], label="tolerance ε_f", **_REFERENCE_STYLE),
        *_phase_handles(present),
    ]
    _finish_legend(fig, True, ax, handles)
    ax.set_title(title or f"{follower}: formation error (log scale, floor {ERROR_FLOOR_M:g} m)")
    return fig


def plot_formation_view(
    result: SimResult,
    follower: str,
    leader: str,
    *,
    eps: float | None = None,
    window: tuple[float, float] | None = None,
    title: str | None = None,
) -> Figure:
    """The follower seen from the leader: along-track (up, forward) against
    across-track (right, starboard) [m], the view formation people look at.

    Positions are r_f − r_l in the leader's course frame (the frame the
    metrics use: :func:`flexfollow.metrics.error_vector`; course held while
    the leader is slower than 0.3 m/s), horizontal part. The leader is a
    triangle at the origin; each slot asked for during the run (D cos Φ at
    bearing Ψ) is a cross with its tolerance circle ε_f; the follower's
    path is coloured by time (light to dark), within ``window`` if given.
    Left: around the leader, zoomed on the slots (the approach from far
    away is cut at the frame; the track figure shows it). Right: the last
    slot asked for, ±5 ε_f (at least ±5 m), where the holding is seen.
    """
    from flexfollow import metrics

    fol, lead = result[follower], result[leader]
    t = result.time
    course = metrics.held_course(lead.velocity)
    rel = fol.position - lead.position
    c, sn = np.cos(course), np.sin(course)
    along = rel[:, 0] * c + rel[:, 1] * sn
    across = -rel[:, 0] * sn + rel[:, 1] * c
    keep = np.ones(t.size, dtype=bool)
    if window is not None:
        keep = (t >= window[0]) & (t <= window[1])
    ref = metrics.reference_in_force(result, follower)
    tol = metrics.tolerance_series(result, follower, eps)
    ok = np.all(np.isfinite(ref), axis=1)
    slots: dict[tuple[float, float, float], float] = {}
    for r, e in zip(ref[ok & keep], tol[ok & keep], strict=True):
        key = (float(r[0]), float(r[1]), float(r[2]))
        slots.setdefault(key, float(e))
    fig = _new_figure(12.0, 6.2, margins=(0.8, 0.2, 0.55, 0.6))
    fig.subplots_adjust(wspace=0.22)
    ax, zoom = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    x, y = across[keep], along[keep]
    thin = max(1, x.size // _MAX_PATH_POINTS)  # drawing only: a long run's path, thinned
    pts = np.column_stack([x[::thin], y[::thin]])
    final: tuple[float, float, float] = (0.0, 0.0, 1.0)
    for panel in (ax, zoom):
        if pts.shape[0] > 1:
            segs = np.stack([pts[:-1], pts[1:]], axis=1)
            lc = LineCollection(list(segs), cmap="Oranges", linewidths=1.3, zorder=3)
            lc.set_array(np.linspace(0.25, 1.0, segs.shape[0]))
            lc.set_clim(0.0, 1.0)
            lc.set_gid("path")
            panel.add_collection(lc, autolim=False)
        (lead_mark,) = panel.plot(0.0, 0.0, ls="none", marker="^", ms=11, color=_LEADER_COLOURS[0])
        lead_mark.set_gid("leader")
        extent = 5.0
        for n, ((d, psi, phi), e) in enumerate(slots.items()):
            horiz = d * math.cos(math.radians(phi))
            sx, sy = horiz * math.sin(math.radians(psi)), horiz * math.cos(math.radians(psi))
            (mark,) = panel.plot(
                sx, sy, ls="none", marker="+", ms=12, mew=1.6, color="black", zorder=5
            )
            mark.set_gid(f"slot:{n}")
            circle = Circle((sx, sy), e, fill=False, ec="black", ls="--", lw=1.0, zorder=4)
            circle.set_gid(f"tolerance:{n}")
            panel.add_patch(circle)
            extent = max(extent, abs(sx) + 4 * e, abs(sy) + 4 * e, 1.25 * horiz)
            final = (sx, sy, e)
        if panel is ax:
            panel.set_xlim(-extent, extent)
            panel.set_ylim(-extent, extent)
        panel.set_aspect("equal")
        panel.grid(True, color="0.9", lw=0.6)
        panel.set_xlabel("across track, starboard + [m]")
    # The zoom: the last slot asked for, ±5 ε_f (at least ±5 m).
    sx, sy, e = final
    half = max(5.0 * e, 5.0)
    zoom.set_xlim(sx - half, sx + half)
    zoom.set_ylim(sy - half, sy + half)
    ax.set_ylabel("along track, ahead + [m]")
    ax.set_title("around the leader", fontsize="medium")
    zoom.set_title(f"at the slot (±{half:g} m)", fontsize="medium")
    ax.legend(
        handles=[
            Line2D([], [], ls="none", marker="^", ms=9, color=_LEADER_COLOURS[0], label=leader),
            Line2D([], [], color="tab:orange", lw=1.3, label=f"{follower} (darker = later)"),
            Line2D([], [], ls="none", marker="+", ms=10, mew=1.6, color="black", label="slot"),
            Line2D([], [], color="black", ls="--", lw=1.0, label="tolerance ε_f"),
        ],
        loc="upper right",
        fontsize="small",
        framealpha=0.85,
    )
    fig.suptitle(title or f"{follower} in {leader}'s frame")
    return fig


PNG_COMPRESSION = 3
"""zlib level of the PNGs :func:`save` writes (0-9; Pillow's default is 6). Measured on
the three figures of a 10-minute Otter pair: 0.70 s and 295 kB at 6, 0.48 s and 358 kB at 3."""


def save(fig: Figure, path: str | Path, *, dpi: float = DPI) -> Path:
    """Write ``fig`` as a PNG at ``dpi`` (150 by default) to ``path``, creating
    the parent directory; the image is exactly figsize × dpi pixels.

    zlib level :data:`PNG_COMPRESSION` (lossless like every level): on a run's
    figures a third less time than the default 6 for files about a fifth larger."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, format="png", pil_kwargs={"compress_level": PNG_COMPRESSION})
    return out


def warm_up() -> None:
    """Draw a summary figure of a 20-second two-body run into memory.

    A process's first figures cost more than later ones: fonts, the renderer
    and the PNG writer are set up on first use. Measured on the three figures
    of a 10-minute Otter pair: 0.77 s first, 0.70 s after; after this
    warm-up (0.3 s) the first cost 0.66 s. The output helper of
    ``flexfollow run`` (:class:`flexfollow.jobs.Helper`) runs it on idle time
    while the simulation runs."""
    import io

    from flexfollow import Follower, Formation, Gains, Limits
    from flexfollow.sim.leaders import ConstantVelocity
    from flexfollow.sim.world import Body, World
    from flexfollow.vehicles.simple_marine import simple_marine

    follower = Follower(Formation(10.0, 90.0), Gains.paper(), Limits(2.0), planar=True)
    world = World(
        [
            Body("leader", trajectory=ConstantVelocity((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))),
            Body("follower", simple_marine(), follower, position=np.array([-5.0, 5.0, 0.0]),
                 leader="leader"),
        ],
        dt=0.5,
    )  # fmt: skip
    result = world.run(20.0)
    fig = plot_summary(result, "follower", "leader", events=(10.0,), title="warm-up")
    fig.savefig(io.BytesIO(), dpi=DPI, format="png", pil_kwargs={"compress_level": PNG_COMPRESSION})
