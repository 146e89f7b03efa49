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

    Per body, ``<name>`` being its name as a ROS 2 name token
    (:func:`ros_names`: ``"Leader UAV"`` → ``Leader_UAV``; the metadata record
    lists both):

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
        follower had one (not while its leader is lost). Only flexfollow's
        profiles report E; a baseline's follower has the channel and no messages.

    Time: every message's log and publish time is ``start_ns`` + the
    simulation time [ns since the Unix epoch, UTC], and ``header.stamp`` is
    the same instant as ``sec``/``nanosec``. ``flexfollow run`` passes the
    scenario's start (``[scenario] start_utc``, else a recorded track's
    first fix, else :data:`flexfollow.cli.DEFAULT_START_UTC`). The
    simulation's ``dt``, the sample interval, ``start_ns`` and the body
    names are in the metadata record ``flexfollow``.

    Encoding: the three message types have a fixed CDR layout per body (a
    stamp, constant frame strings, then float64s), so each topic's whole
    series is encoded at once with numpy (``_FixedLayout``); the bytes are
    those of the reference encoder, ``mcap_ros2`` (tested). The file is
    written by :class:`flexfollow._mcap.BulkWriter`, which builds every
    message record of a block with numpy and writes the bytes the ``mcap``
    package's writer writes for the same messages (tested): chunks of
    :data:`MCAP_CHUNK_BYTES`, zstd-compressed, indexed, with statistics and
    a summary.
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from mcap.well_known import MessageEncoding, SchemaEncoding

from flexfollow import __version__
from flexfollow._mcap import BulkWriter, Stream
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


_BLOCK_ROWS = 20_000
"""Rows converted to text at a time: the CSV writers' memory does not grow with the run."""


def _track_rows(
    track: VehicleTrack, time: list[float], decimals: int | None
) -> Iterable[np.ndarray]:
    for a in range(0, len(time), _BLOCK_ROWS):
        b = min(a + _BLOCK_ROWS, len(time))
        rows = np.empty((b - a, len(CSV_COLUMNS)), dtype=object)
        rows[:, 0] = time[a:b]
        rows[:, 1] = track.name
        rows[:, 2:5] = _cells(track.position[a:b], decimals)
        rows[:, 5:8] = _cells(track.velocity[a:b], decimals)
        rows[:, 8] = _cells(np.degrees(track.heading[a:b]), decimals)
        rows[:, 9] = _cells(np.degrees(track.yaw_rate[a:b]), decimals)
        rows[:, 10:13] = _cells(track.command[a:b], decimals)
        rows[:, 13] = _names(np.asarray(track.status[a:b]), _STATUS_NAMES)
        rows[:, 14] = _names(np.asarray(track.phase[a:b]), _PHASE_NAMES)
        rows[:, 15:18] = _cells(track.error[a:b], decimals)
        rows[:, 18] = _cells(track.lookahead[a:b], decimals)
        rows[:, 19:22] = _cells(track.equilibrium[a:b], decimals)
        rows[:, 22:25] = _cells(track.reference[a:b], decimals)
        yield rows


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
    blocks = (rows for tr in result.tracks for rows in _track_rows(tr, time, decimals))
    return _write_rows(path, CSV_COLUMNS, blocks)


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


def _body_velocity_flu(velocity_ned: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Over-ground NED velocity (T, 3) in the body FLU frame of a yaw-only attitude."""
    c, s = np.cos(heading), np.sin(heading)
    vn, ve, vd = velocity_ned[:, 0], velocity_ned[:, 1], velocity_ned[:, 2]
    return np.stack([c * vn + s * ve, s * vn - c * ve, -vd], axis=1)


_MCAP_BLOCK = 5_000
"""Samples encoded at a time by :func:`write_mcap` (bounds its memory)."""

MCAP_CHUNK_BYTES = 4 * 1024 * 1024
"""Uncompressed bytes after which :func:`write_mcap` closes a chunk (each chunk is
zstd-compressed and indexed; readers seek by chunk)."""

_CDR_LE = b"\x00\x01\x00\x00"
"""CDR encapsulation header: plain CDR, little-endian (what ROS 2 writes)."""


def _cdr_string(text: str, offset: int) -> tuple[bytes, int]:
    """A CDR string at payload ``offset``: padding to 4, uint32 length with NUL, bytes, NUL."""
    pad = -offset % 4
    raw = text.encode() + b"\x00"
    return b"\x00" * pad + len(raw).to_bytes(4, "little") + raw, offset + pad + 4 + len(raw)


class _FixedLayout:
    """A ROS 2 message whose CDR bytes have a fixed layout for one body: a
    ``builtin_interfaces/Time`` stamp first, constant strings, then a block
    of float64 values — the shape of every message :func:`write_mcap` writes.

    The whole series is encoded at once into a numpy structured array (one
    record per message), which is what makes the log cheap to write. The
    bytes are those of the reference encoder (``mcap_ros2``), checked in the
    tests: alignment is relative to the payload after the 4-byte
    encapsulation header, a float64 is aligned to 8.
    """

    def __init__(self, strings: Sequence[str], n_floats: int) -> None:
        offset = 8  # stamp: int32 sec, uint32 nanosec
        middle = b""
        for text in strings:
            chunk, offset = _cdr_string(text, offset)
            middle += chunk
        pad = -offset % 8
        middle += b"\x00" * pad
        offset += pad
        self.n_floats = n_floats
        self.size = 4 + offset + 8 * n_floats
        self.dtype = np.dtype(
            {
                "names": ["head", "sec", "nanosec", "middle", "values"],
                "formats": ["S4", "<i4", "<u4", f"S{len(middle)}" if middle else "V0",
                            ("<f8", (n_floats,))],
                "offsets": [0, 4, 8, 12, 4 + offset],
                "itemsize": self.size,
            }
        )  # fmt: skip
        self.middle = middle

    def encode(self, sec: np.ndarray, nanosec: np.ndarray, values: np.ndarray) -> bytes:
        """All messages' CDR bytes, concatenated (``size`` bytes each)."""
        rec = np.zeros(sec.shape[0], dtype=self.dtype)
        rec["head"] = _CDR_LE
        rec["sec"] = sec
        rec["nanosec"] = nanosec
        if self.middle:
            rec["middle"] = self.middle
        rec["values"] = values
        return rec.tobytes()


def ros_names(names: Sequence[str]) -> dict[str, str]:
    """Each body name as a ROS 2 name token, distinct: the ``<name>`` of the MCAP's
    topics and frames. ROS 2 allows letters, digits and single underscores, not a
    leading digit: every other run of characters becomes one ``_`` (``"Leader UAV"`` →
    ``Leader_UAV``, ``"usv-2"`` → ``usv_2``), a leading digit gets ``v_`` in front,
    and a token taken already gets ``_2``, ``_3``, … (names that are tokens already
    keep theirs, whatever order they come in)."""
    tokens: dict[str, str] = {}
    for name in names:
        token = re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_") or "vehicle"
        tokens[name] = f"v_{token}" if token[0].isdigit() else token
    taken = {t for n, t in tokens.items() if n == t}
    out: dict[str, str] = {}
    for name in names:
        token = tokens[name]
        if name != token:
            base, k = token, 2
            while token in taken:
                token, k = f"{base}_{k}", k + 1
            taken.add(token)
        out[name] = token
    return out


def write_mcap(
    result: SimResult,
    path: str | Path,
    *,
    every_n: int = 1,
    start_ns: int = 0,
) -> Path:
    """Write the result as an MCAP log of ROS 2 messages (see the module docstring).

    ``every_n``: write every n-th sample only (samples 0, n, 2n, …), for
    smaller files. ``start_ns``: the wall-clock instant of t = 0 [ns since
    the Unix epoch, UTC] (:data:`DEFAULT_START_UTC` in the CLI when the
    scenario names none); every stamp is ``start_ns`` + t. Returns the path.
    """
    if isinstance(every_n, bool) or not isinstance(every_n, int) or every_n < 1:
        raise ValueError(f"write_mcap: every_n must be a positive integer, got {every_n!r}")
    if isinstance(start_ns, bool) or not isinstance(start_ns, int) or start_ns < 0:
        raise ValueError(f"write_mcap: start_ns must be a non-negative integer, got {start_ns!r}")
    out = Path(path)
    steps = np.arange(0, len(result.time), every_n)
    times_ns = start_ns + np.round(np.asarray(result.time, dtype=np.float64)[steps] * 1e9).astype(
        np.int64
    )
    sec, nanosec = np.divmod(times_ns, 1_000_000_000)
    if sec.size and sec[-1] > np.iinfo(np.int32).max:
        raise ValueError(f"write_mcap: stamps beyond 2038 do not fit ROS 2 Time (sec {sec[-1]})")
    ros = ros_names(result.names)
    with out.open("wb") as f:
        writer = BulkWriter(f, chunk_size=MCAP_CHUNK_BYTES)
        writer.start(profile="ros2", library=f"flexfollow/{__version__}")
        schemas = {
            name: writer.register_schema(name, SchemaEncoding.ROS2, text.encode())
            for name, text in (
                ("nav_msgs/msg/Odometry", ODOMETRY_MSGDEF),
                ("geometry_msgs/msg/TwistStamped", TWIST_STAMPED_MSGDEF),
                ("geometry_msgs/msg/PointStamped", POINT_STAMPED_MSGDEF),
            )
        }
        writer.add_metadata(
            "flexfollow",
            {
                "dt_s": repr(float(result.dt)),
                "sample_dt_s": repr(float(result.sample_dt * every_n)),
                "start_ns": str(start_ns),
                "bodies": ",".join(result.names),
                "ros_names": json.dumps(ros, ensure_ascii=False),  # names may hold commas
                "frame": "ENU",
            },
        )
        # Encoded a block of samples at a time (memory stays bounded), the
        # bodies' messages interleaved in time order (readers prefer it).
        channels: dict[str, int] = {}
        for a in range(0, steps.size, _MCAP_BLOCK):
            b = min(a + _MCAP_BLOCK, steps.size)
            streams: list[Stream] = []
            for track in result.tracks:
                streams_of = _body_streams(track, steps[a:b], ros[track.name])
                for topic, schema, layout, values, which in streams_of:
                    if topic not in channels:
                        channels[topic] = writer.register_channel(
                            topic, MessageEncoding.CDR, schemas[schema]
                        )
                    data = layout.encode(sec[a:b], nanosec[a:b], values)
                    rows = np.frombuffer(data, dtype=np.uint8).reshape(b - a, layout.size)
                    streams.append(Stream(channels[topic], rows, which))
            writer.add_block(times_ns[a:b], streams)
        writer.finish()
    return out


def _body_streams(
    track: VehicleTrack, steps: np.ndarray, name: str
) -> list[tuple[str, str, _FixedLayout, np.ndarray, np.ndarray]]:
    """One body's topics, under its ROS name ``name`` (:func:`ros_names`):
    (topic, schema, layout, (N, n) float values, (N,) which to write)."""
    for what in ("position", "velocity", "heading", "yaw_rate"):
        if not np.isfinite(np.asarray(getattr(track, what))[steps]).all():
            raise ValueError(f"write_mcap: body {track.name!r} has a non-finite {what}")
    n = steps.size
    heading = np.asarray(track.heading, dtype=np.float64)[steps]
    yaw = np.mod(np.pi / 2.0 - heading + np.pi, 2.0 * np.pi) - np.pi
    # Odometry floats: position 3, orientation 4, covariance 36, linear 3, angular 3, covariance 36.
    odom = np.zeros((n, 85))
    odom[:, 0:3] = ned_to_enu(np.asarray(track.position, dtype=np.float64)[steps])
    odom[:, 5] = np.sin(yaw / 2.0)
    odom[:, 6] = np.cos(yaw / 2.0)
    odom[:, 43:46] = _body_velocity_flu(
        np.asarray(track.velocity, dtype=np.float64)[steps], heading
    )
    odom[:, 48] = -np.asarray(track.yaw_rate, dtype=np.float64)[steps]
    out = [
        (
            f"/{name}/odom",
            "nav_msgs/msg/Odometry",
            _FixedLayout((MAP_FRAME, f"{name}/base_link"), 85),
            odom,
            np.ones(n, dtype=bool),
        )
    ]
    cmd_ned = np.asarray(track.command, dtype=np.float64)[steps]
    twist = np.zeros((n, 6))
    twist[:, 0:3] = np.nan_to_num(ned_to_enu(cmd_ned))
    out.append(
        (
            f"/{name}/cmd_vel",
            "geometry_msgs/msg/TwistStamped",
            _FixedLayout((MAP_FRAME,), 6),
            twist,
            np.isfinite(cmd_ned).all(axis=1),
        )
    )
    if track.leader is not None:
        e_ned = np.asarray(track.equilibrium, dtype=np.float64)[steps]
        out.append(
            (
                f"/{name}/equilibrium",
                "geometry_msgs/msg/PointStamped",
                _FixedLayout((MAP_FRAME,), 3),
                np.nan_to_num(ned_to_enu(e_ned)),
                np.isfinite(e_ned).all(axis=1),
            )
        )
    return out
