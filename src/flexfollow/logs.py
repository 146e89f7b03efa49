"""Write a simulation result as CSV time series and as an MCAP log of ROS 2 messages.

CSV (:func:`write_csv`, :func:`write_tow_csv`)
    Long format: one row per time step and vehicle (or tow), a header row
    with the unit in every column name. Values are in the library's frame
    (NED, SI; angles in degrees as the names say). A NaN is an empty cell;
    ``status`` and ``phase`` are lower-case names, empty where none.
    By default every value is written exactly (shortest round-trip
    ``repr``); ``decimals`` rounds them for smaller files. ``t_s`` is always
    rounded to 1 ns (``0.15``, not ``0.15000000000000002``).

MCAP (:func:`write_mcap`)
    A ``ros2``-profile MCAP file with CDR-encoded ROS 2 Humble messages,
    written without ROS (:mod:`mcap_ros2`); Foxglove and ``ros2 bag`` open it.
    Message definitions are the ``*_MSGDEF`` constants below, in the
    concatenated form rosbag2 stores (the main definition, then one
    ``MSG: pkg/Type`` block per dependency).

    Per body ``<name>``:

    ``/<name>/odom`` — ``nav_msgs/msg/Odometry``
        ``header.frame_id = "map"``, ``child_frame_id = "<name>/base_link"``.
        *Pose* in ``map``, which is **ENU** (x east, y north, z up; ROS
        REP 103/105): position = ``ned_to_enu(position)``; orientation = the
        rotation by the ENU yaw ``heading_to_enu_yaw(heading)`` about z
        (roll and pitch are not in the result, so they are zero), written
        as ``(0, 0, sin(yaw/2), cos(yaw/2))`` with ``w`` set explicitly.
        *Twist* in the child frame (body **FLU**: x forward, y left, z up),
        as REP 105 asks of Odometry: the velocity over ground rotated by the
        heading into the body frame (yaw-only rotation, so its norm is the
        ground speed), ``angular.z = −yaw_rate`` (NED yaw rate is about
        down). Covariances are 36 zeros (unknown, not "exact").

    ``/<name>/cmd_vel`` — ``geometry_msgs/msg/TwistStamped``
        The controller's velocity set-point ν, converted NED → ENU, in frame
        ``"map"``. **This is a world-frame velocity set-point, not the usual
        body-frame ``cmd_vel``**; ``angular`` is zero. Steps where ν is not
        finite (prescribed trajectories, the final sample) are not written.

    ``/<name>/equilibrium`` — ``geometry_msgs/msg/PointStamped`` (followers)
        The guidance equilibrium point E in ENU, frame ``"map"``, where the
        follower had one (not while its leader is lost).

    Time: every message's log and publish time is the simulation time
    [ns] (t = 0 → 0 ns) and ``header.stamp`` is the same instant as
    ``sec``/``nanosec``. The simulation's ``dt`` and body names are in the
    metadata record ``flexfollow``.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from mcap_ros2.writer import Writer as Ros2Writer

from flexfollow.geometry import ned_to_enu
from flexfollow.guidance import Phase
from flexfollow.sim.world import SimResult, VehicleTrack
from flexfollow.state import FollowerStatus

__all__ = [
    "CSV_COLUMNS",
    "MAP_FRAME",
    "ODOMETRY_MSGDEF",
    "POINT_STAMPED_MSGDEF",
    "TOW_CSV_COLUMNS",
    "TWIST_STAMPED_MSGDEF",
    "write_csv",
    "write_mcap",
    "write_tow_csv",
]

CSV_COLUMNS: tuple[str, ...] = (
    "t_s",
    "vehicle",
    "north_m",
    "east_m",
    "down_m",
    "v_north_mps",
    "v_east_mps",
    "v_down_mps",
    "heading_deg",
    "yaw_rate_dps",
    "cmd_v_north_mps",
    "cmd_v_east_mps",
    "cmd_v_down_mps",
    "status",
    "phase",
    "l_north_m",
    "l_east_m",
    "l_down_m",
    "lookahead_m",
    "eq_north_m",
    "eq_east_m",
    "eq_down_m",
    "ref_distance_m",
    "ref_bearing_deg",
    "ref_elevation_deg",
)
"""Columns of :func:`write_csv`, in order."""

TOW_CSV_COLUMNS: tuple[str, ...] = (
    "t_s",
    "tow",
    "tension_a_N",
    "tension_b_N",
    "tension_max_N",
    "stretch_m",
    "chord_m",
)
"""Columns of :func:`write_tow_csv`, in order (``tow`` is ``"<a>-<b>"``)."""

MAP_FRAME = "map"
"""The world frame of the MCAP log (ENU)."""

# --- ROS 2 Humble message definitions (rosbag2's concatenated msgdef form) ---

_SEP = "=" * 80 + "\n"


def _block(name: str, text: str) -> str:
    return f"{_SEP}MSG: {name}\n{text}"


_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_POINT = "float64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_POSE = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
_POSE_COV = "geometry_msgs/Pose pose\nfloat64[36] covariance\n"
_TWIST = "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
_TWIST_COV = "geometry_msgs/Twist twist\nfloat64[36] covariance\n"
_HEADER_BLOCKS = _block("std_msgs/Header", _HEADER) + _block("builtin_interfaces/Time", _TIME)
_TWIST_BLOCKS = _block("geometry_msgs/Twist", _TWIST) + _block("geometry_msgs/Vector3", _VECTOR3)

ODOMETRY_MSGDEF = (
    "std_msgs/Header header\n"
    "string child_frame_id\n"
    "geometry_msgs/PoseWithCovariance pose\n"
    "geometry_msgs/TwistWithCovariance twist\n"
    + _HEADER_BLOCKS
    + _block("geometry_msgs/PoseWithCovariance", _POSE_COV)
    + _block("geometry_msgs/Pose", _POSE)
    + _block("geometry_msgs/Point", _POINT)
    + _block("geometry_msgs/Quaternion", _QUATERNION)
    + _block("geometry_msgs/TwistWithCovariance", _TWIST_COV)
    + _TWIST_BLOCKS
)
"""``nav_msgs/msg/Odometry`` (ROS 2 Humble) with its dependencies."""

TWIST_STAMPED_MSGDEF = "std_msgs/Header header\ngeometry_msgs/Twist twist\n" + (
    _HEADER_BLOCKS + _TWIST_BLOCKS
)
"""``geometry_msgs/msg/TwistStamped`` (ROS 2 Humble) with its dependencies."""

POINT_STAMPED_MSGDEF = "std_msgs/Header header\ngeometry_msgs/Point point\n" + (
    _HEADER_BLOCKS + _block("geometry_msgs/Point", _POINT)
)
"""``geometry_msgs/msg/PointStamped`` (ROS 2 Humble) with its dependencies."""

_STATUS_NAMES = [s.value for s in FollowerStatus]  # codes index FollowerStatus order
_PHASE_NAMES = {int(p): p.name.lower() for p in Phase}
_ZERO_COV = [0.0] * 36


# --- CSV ---


def _time_column(result: SimResult) -> list[float]:
    out: list[float] = np.round(np.asarray(result.time, dtype=np.float64), 9).tolist()
    return out


def _cells(values: np.ndarray, decimals: int | None) -> np.ndarray:
    """A float array as an object array of Python floats, None (empty cell) for NaN."""
    arr = np.asarray(values, dtype=np.float64)
    if decimals is not None:
        arr = np.round(arr, decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    obj = arr.astype(object)
    obj[~np.isfinite(arr)] = None
    return obj


def _names(codes: np.ndarray, names: dict[int, str] | list[str]) -> np.ndarray:
    lookup = dict(enumerate(names)) if isinstance(names, list) else names
    out = np.empty(codes.shape, dtype=object)
    for code in np.unique(codes):
        out[codes == code] = lookup.get(int(code), "")
    return out


def _track_rows(track: VehicleTrack, time: list[float], decimals: int | None) -> np.ndarray:
    n = len(time)
    rows = np.empty((n, len(CSV_COLUMNS)), dtype=object)
    rows[:, 0] = time
    rows[:, 1] = track.name
    rows[:, 2:5] = _cells(track.position, decimals)
    rows[:, 5:8] = _cells(track.velocity, decimals)
    rows[:, 8] = _cells(np.degrees(track.heading), decimals)
    rows[:, 9] = _cells(np.degrees(track.yaw_rate), decimals)
    rows[:, 10:13] = _cells(track.command, decimals)
    rows[:, 13] = _names(np.asarray(track.status), _STATUS_NAMES)
    rows[:, 14] = _names(np.asarray(track.phase), _PHASE_NAMES)
    rows[:, 15:18] = _cells(track.error, decimals)
    rows[:, 18] = _cells(track.lookahead, decimals)
    rows[:, 19:22] = _cells(track.equilibrium, decimals)
    rows[:, 22:25] = _cells(track.reference, decimals)
    return rows


def _write_rows(path: str | Path, header: Iterable[str], blocks: Iterable[np.ndarray]) -> Path:
    out = Path(path)
    with out.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for block in blocks:
            w.writerows(block.tolist())
    return out


def write_csv(result: SimResult, path: str | Path, *, decimals: int | None = None) -> Path:
    """Write every body's time series as one long-format CSV; returns the path.

    Rows are grouped by body (in ``result.names`` order), then time; columns
    are :data:`CSV_COLUMNS`. ``decimals``: None writes every value exactly;
    an integer rounds each value (in its column's unit) to that many decimals.
    """
    time = _time_column(result)
    return _write_rows(path, CSV_COLUMNS, (_track_rows(tr, time, decimals) for tr in result.tracks))


def write_tow_csv(result: SimResult, path: str | Path, *, decimals: int | None = None) -> Path:
    """Write every tow's time series (:data:`TOW_CSV_COLUMNS`); returns the path.

    Raises:
        ValueError: the result has no tows.
    """
    if not result.tows:
        raise ValueError("write_tow_csv: the result has no tows")
    time = _time_column(result)

    def blocks() -> Iterable[np.ndarray]:
        for tow in result.tows:
            rows = np.empty((len(time), len(TOW_CSV_COLUMNS)), dtype=object)
            rows[:, 0] = time
            rows[:, 1] = f"{tow.a}-{tow.b}"
            data = np.stack(
                [tow.tension_a, tow.tension_b, tow.tension_max, tow.stretch, tow.chord], axis=1
            )
            rows[:, 2:] = _cells(data, decimals)
            yield rows

    return _write_rows(path, TOW_CSV_COLUMNS, blocks())


# --- MCAP ---


def _stamp(ns: int) -> dict[str, int]:
    sec, nanosec = divmod(ns, 1_000_000_000)
    return {"sec": sec, "nanosec": nanosec}


def _xyz(v: list[float]) -> dict[str, float]:
    return {"x": v[0], "y": v[1], "z": v[2]}


def _body_velocity_flu(velocity_ned: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Over-ground NED velocity (T, 3) in the body FLU frame of a yaw-only attitude."""
    c, s = np.cos(heading), np.sin(heading)
    vn, ve, vd = velocity_ned[:, 0], velocity_ned[:, 1], velocity_ned[:, 2]
    return np.stack([c * vn + s * ve, s * vn - c * ve, -vd], axis=1)


def write_mcap(result: SimResult, path: str | Path, *, every_n: int = 1) -> Path:
    """Write the result as an MCAP log of ROS 2 messages (see the module docstring).

    ``every_n``: write every n-th step only (steps 0, n, 2n, …), for smaller
    files. Returns the path.
    """
    if isinstance(every_n, bool) or not isinstance(every_n, int) or every_n < 1:
        raise ValueError(f"write_mcap: every_n must be a positive integer, got {every_n!r}")
    out = Path(path)
    steps = np.arange(0, len(result.time), every_n)
    times_ns = [round(float(t) * 1e9) for t in np.asarray(result.time)[steps]]
    with out.open("wb") as f:
        writer = Ros2Writer(f)
        odom_schema = writer.register_msgdef("nav_msgs/msg/Odometry", ODOMETRY_MSGDEF)
        twist_schema = writer.register_msgdef(
            "geometry_msgs/msg/TwistStamped", TWIST_STAMPED_MSGDEF
        )
        point_schema = writer.register_msgdef(
            "geometry_msgs/msg/PointStamped", POINT_STAMPED_MSGDEF
        )
        writer.add_metadata(
            "flexfollow",
            {"dt_s": repr(float(result.dt)), "bodies": ",".join(result.names), "frame": "ENU"},
        )
        # Interleave the bodies' messages in time order (readers prefer it).
        per_body = [_body_messages(tr, steps) for tr in result.tracks]
        for j, ns in enumerate(times_ns):
            stamp = _stamp(ns)
            for name, (odom, cmd, equi) in zip(result.names, per_body, strict=True):
                header = {"stamp": stamp, "frame_id": MAP_FRAME}
                msg: dict[str, Any] = odom[j]
                msg["header"] = header
                writer.write_message(
                    f"/{name}/odom", odom_schema, msg, log_time=ns, publish_time=ns
                )
                if cmd[j] is not None:
                    twist = {"header": header, "twist": cmd[j]}
                    writer.write_message(
                        f"/{name}/cmd_vel", twist_schema, twist, log_time=ns, publish_time=ns
                    )
                if equi is not None and equi[j] is not None:
                    point = {"header": header, "point": equi[j]}
                    writer.write_message(
                        f"/{name}/equilibrium", point_schema, point, log_time=ns, publish_time=ns
                    )
        writer.finish()  # type: ignore[no-untyped-call]
    return out


_Messages = tuple[
    list[dict[str, Any]], list[dict[str, Any] | None], list[dict[str, Any] | None] | None
]


def _body_messages(track: VehicleTrack, steps: np.ndarray) -> _Messages:
    """One body's odometry bodies, cmd_vel twists and equilibrium points (None = skip)."""
    child = f"{track.name}/base_link"
    for what in ("position", "velocity", "heading", "yaw_rate"):
        if not np.isfinite(np.asarray(getattr(track, what))[steps]).all():
            raise ValueError(f"write_mcap: body {track.name!r} has a non-finite {what}")
    heading = np.asarray(track.heading, dtype=np.float64)[steps]
    pos = ned_to_enu(np.asarray(track.position)[steps]).tolist()
    yaw = np.mod(np.pi / 2.0 - heading + np.pi, 2.0 * np.pi) - np.pi
    qz, qw = np.sin(yaw / 2.0).tolist(), np.cos(yaw / 2.0).tolist()
    vel = _body_velocity_flu(np.asarray(track.velocity, dtype=np.float64)[steps], heading).tolist()
    wz = (-np.asarray(track.yaw_rate, dtype=np.float64)[steps]).tolist()
    odom = [
        {
            "child_frame_id": child,
            "pose": {
                "pose": {
                    "position": _xyz(p),
                    "orientation": {"x": 0.0, "y": 0.0, "z": z, "w": w},
                },
                "covariance": _ZERO_COV,
            },
            "twist": {
                "twist": {"linear": _xyz(v), "angular": {"x": 0.0, "y": 0.0, "z": r}},
                "covariance": _ZERO_COV,
            },
        }
        for p, z, w, v, r in zip(pos, qz, qw, vel, wz, strict=True)
    ]
    cmd_ned = np.asarray(track.command, dtype=np.float64)[steps]
    cmd_ok = np.isfinite(cmd_ned).all(axis=1).tolist()
    cmd_enu = ned_to_enu(cmd_ned).tolist()
    zero = {"x": 0.0, "y": 0.0, "z": 0.0}
    cmd: list[dict[str, Any] | None] = [
        {"linear": _xyz(c), "angular": zero} if ok else None
        for c, ok in zip(cmd_enu, cmd_ok, strict=True)
    ]
    equi: list[dict[str, Any] | None] | None = None
    if track.leader is not None:
        e_ned = np.asarray(track.equilibrium, dtype=np.float64)[steps]
        e_ok = np.isfinite(e_ned).all(axis=1).tolist()
        equi = [
            _xyz(e) if ok else None for e, ok in zip(ned_to_enu(e_ned).tolist(), e_ok, strict=True)
        ]
    return odom, cmd, equi
