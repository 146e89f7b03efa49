"""CSV and MCAP logs of a simulation result (flexfollow.logs)."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from flexfollow import demo, logs
from flexfollow.geometry import heading_to_enu_yaw, ned_to_enu, wrap_pi
from flexfollow.guidance import Phase
from flexfollow.sim.world import SimResult, TowTrack
from flexfollow.state import FollowerStatus

DURATION = 120.0
NUMERIC = [c for c in logs.CSV_COLUMNS if c not in ("vehicle", "status", "phase")]


@pytest.fixture(scope="module")
def result() -> SimResult:
    return demo.build(3).run(DURATION)


@pytest.fixture(scope="module")
def csv_rows(result: SimResult, tmp_path_factory: pytest.TempPathFactory) -> list[list[str]]:
    path = logs.write_csv(result, tmp_path_factory.mktemp("csv") / "run.csv")
    with path.open(newline="") as f:
        return list(csv.reader(f))


@pytest.fixture(scope="module")
def mcap_messages(
    result: SimResult, tmp_path_factory: pytest.TempPathFactory
) -> list[tuple[Any, Any, Any, Any]]:
    path = logs.write_mcap(result, tmp_path_factory.mktemp("mcap") / "run.mcap")
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return list(reader.iter_decoded_messages())


def _expected_numeric(result: SimResult) -> np.ndarray:
    """The CSV's numeric columns, straight from the result arrays."""
    blocks = []
    for tr in result.tracks:
        blocks.append(
            np.column_stack(
                [
                    np.round(result.time, 9),
                    tr.position,
                    tr.velocity,
                    np.degrees(tr.heading),
                    np.degrees(tr.yaw_rate),
                    tr.command,
                    tr.error,
                    tr.lookahead,
                    tr.equilibrium,
                    tr.reference,
                ]
            )
        )
    return np.vstack(blocks)


def _read_numeric(rows: list[list[str]]) -> np.ndarray:
    header, body = rows[0], rows[1:]
    idx = [header.index(c) for c in NUMERIC]
    return np.array([[float(r[i]) if r[i] else math.nan for i in idx] for r in body])


# --- CSV ---


def test_csv_header_has_units_and_row_count(result: SimResult, csv_rows: list[list[str]]) -> None:
    header = csv_rows[0]
    assert tuple(header) == logs.CSV_COLUMNS
    units = ("_s", "_m", "_mps", "_deg", "_dps")
    assert all(c.endswith(units) for c in NUMERIC)
    assert len(csv_rows) - 1 == len(result.time) * len(result.names)
    assert all(len(r) == len(header) for r in csv_rows)


def test_csv_values_equal_result_arrays(result: SimResult, csv_rows: list[list[str]]) -> None:
    got = _read_numeric(csv_rows)
    np.testing.assert_array_equal(got, _expected_numeric(result))  # exact, NaN where NaN


def test_csv_spot_checks(result: SimResult, csv_rows: list[list[str]]) -> None:
    header = csv_rows[0]
    col = {c: header.index(c) for c in header}
    n_t = len(result.time)
    f = result["follower"]
    k = n_t - 2  # a late step: the follower is tracking, in some phase
    row = csv_rows[1 + n_t + k]
    assert row[col["vehicle"]] == "follower"
    assert float(row[col["t_s"]]) == pytest.approx(result.time[k], abs=1e-12)
    assert float(row[col["north_m"]]) == f.position[k, 0]
    assert float(row[col["v_down_mps"]]) == f.velocity[k, 2]
    assert float(row[col["heading_deg"]]) == math.degrees(f.heading[k])
    assert float(row[col["eq_east_m"]]) == f.equilibrium[k, 1]
    assert float(row[col["ref_bearing_deg"]]) == 270.0
    assert row[col["status"]] == list(FollowerStatus)[f.status[k]].value
    assert row[col["phase"]] == Phase(f.phase[k]).name.lower()
    # The leader is not a follower: status, phase, guidance and reference are empty.
    lead = csv_rows[1 + k]
    assert lead[col["vehicle"]] == "leader"
    for c in ("status", "phase", "l_north_m", "lookahead_m", "eq_down_m", "ref_distance_m"):
        assert lead[col[c]] == ""
    # Status and phase names over the whole run.
    statuses = [r[col["status"]] for r in csv_rows[1 + n_t :]]
    expected = [list(FollowerStatus)[s].value if s >= 0 else "" for s in f.status]
    assert statuses == expected
    phases = {r[col["phase"]] for r in csv_rows[1 + n_t :]}
    assert phases <= {"", "approach", "assembly", "formation"}
    assert "formation" in phases or "assembly" in phases


def test_csv_decimals_rounds(result: SimResult, tmp_path: Path) -> None:
    path = logs.write_csv(result, tmp_path / "r.csv", decimals=3)
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    got = _read_numeric(rows)
    want = _expected_numeric(result)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=0.0, atol=0.5e-3 + 1e-12)
    exact = logs.write_csv(result, tmp_path / "exact.csv")
    assert path.stat().st_size < 0.8 * exact.stat().st_size


def test_tow_csv(result: SimResult, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no tows"):
        logs.write_tow_csv(result, tmp_path / "none.csv")
    n = len(result.time)
    rng = np.random.default_rng(0)
    cols = rng.uniform(0.0, 500.0, (5, n))
    cols[0, 3] = math.nan
    towed = dataclasses.replace(result, tows=(TowTrack("leader", "follower", *cols),))
    path = logs.write_tow_csv(towed, tmp_path / "tow.csv")
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == logs.TOW_CSV_COLUMNS
    assert len(rows) == n + 1
    assert {r[1] for r in rows[1:]} == {"leader-follower"}
    assert rows[4][2] == ""
    got = np.array([[float(x) if x else math.nan for x in r[2:]] for r in rows[1:]])
    np.testing.assert_array_equal(got, cols.T)


# --- MCAP ---


def _by_topic(msgs: list[tuple[Any, Any, Any, Any]]) -> dict[str, list[tuple[Any, Any, Any]]]:
    out: dict[str, list[tuple[Any, Any, Any]]] = {}
    for schema, channel, message, decoded in msgs:
        out.setdefault(channel.topic, []).append((schema, message, decoded))
    return out


def test_mcap_topics_schemas_counts(
    result: SimResult, mcap_messages: list[tuple[Any, Any, Any, Any]]
) -> None:
    topics = _by_topic(mcap_messages)
    assert set(topics) == {
        "/leader/odom",
        "/leader/cmd_vel",
        "/follower/odom",
        "/follower/cmd_vel",
        "/follower/equilibrium",
    }
    schema_of = {t: {s.name for s, _, _ in m} for t, m in topics.items()}
    for name in result.names:
        assert schema_of[f"/{name}/odom"] == {"nav_msgs/msg/Odometry"}
        assert schema_of[f"/{name}/cmd_vel"] == {"geometry_msgs/msg/TwistStamped"}
        assert len(topics[f"/{name}/odom"]) == len(result.time)
        n_cmd = int(np.isfinite(result[name].command).all(axis=1).sum())
        assert n_cmd >= len(result.time) - 1
        assert len(topics[f"/{name}/cmd_vel"]) == n_cmd
    assert schema_of["/follower/equilibrium"] == {"geometry_msgs/msg/PointStamped"}
    n_eq = int(np.isfinite(result["follower"].equilibrium).all(axis=1).sum())
    assert 0 < n_eq == len(topics["/follower/equilibrium"])
    assert all(s.encoding == "ros2msg" for s, _, _, _ in mcap_messages)


def test_mcap_odometry_frames(
    result: SimResult, mcap_messages: list[tuple[Any, Any, Any, Any]]
) -> None:
    topics = _by_topic(mcap_messages)
    for name in result.names:
        tr = result[name]
        odoms = [d for _, _, d in topics[f"/{name}/odom"]]
        pos = np.array([[o.pose.pose.position.x, o.pose.pose.position.y,
                         o.pose.pose.position.z] for o in odoms])  # fmt: skip
        np.testing.assert_allclose(pos, ned_to_enu(tr.position), rtol=0.0, atol=1e-12)
        twist = np.array([[o.twist.twist.linear.x, o.twist.twist.linear.y,
                           o.twist.twist.linear.z] for o in odoms])  # fmt: skip
        np.testing.assert_allclose(
            np.linalg.norm(twist, axis=1), np.linalg.norm(tr.velocity, axis=1), atol=1e-12
        )
        for k, o in enumerate(odoms):
            assert o.header.frame_id == "map"
            assert o.child_frame_id == f"{name}/base_link"
            q = o.pose.pose.orientation
            assert math.hypot(q.x, q.y, q.z, q.w) == pytest.approx(1.0, abs=1e-12)
            assert q.x == q.y == 0.0
            yaw = 2.0 * math.atan2(q.z, q.w)
            assert abs(wrap_pi(yaw - heading_to_enu_yaw(tr.heading[k]))) < 1e-12
            # Body FLU twist rotated back by the yaw is the ENU ground velocity.
            v = o.twist.twist.linear
            c, s = math.cos(yaw), math.sin(yaw)
            enu = ned_to_enu(tr.velocity[k])
            assert c * v.x - s * v.y == pytest.approx(enu[0], abs=1e-12)
            assert s * v.x + c * v.y == pytest.approx(enu[1], abs=1e-12)
            assert v.z == pytest.approx(enu[2], abs=1e-12)
            assert o.twist.twist.angular.z == -tr.yaw_rate[k]
            assert len(o.pose.covariance) == len(o.twist.covariance) == 36
            assert not any(o.pose.covariance) and not any(o.twist.covariance)


def test_mcap_forward_speed_when_moving_straight(
    result: SimResult, mcap_messages: list[tuple[Any, Any, Any, Any]]
) -> None:
    # The leader starts heading along its velocity: body twist is (speed, 0, 0).
    o = _by_topic(mcap_messages)["/leader/odom"][0][2]
    speed = float(np.linalg.norm(result["leader"].velocity[0]))
    assert o.twist.twist.linear.x == pytest.approx(speed, rel=1e-3)
    assert abs(o.twist.twist.linear.y) < 1e-2 * speed


def test_mcap_cmd_vel_and_equilibrium_in_enu(
    result: SimResult, mcap_messages: list[tuple[Any, Any, Any, Any]]
) -> None:
    topics = _by_topic(mcap_messages)
    step = {round(t * 1e9): k for k, t in enumerate(result.time.tolist())}
    f = result["follower"]
    for _, message, d in topics["/follower/cmd_vel"]:
        k = step[message.log_time]
        assert d.header.frame_id == "map"
        lin = [d.twist.linear.x, d.twist.linear.y, d.twist.linear.z]
        np.testing.assert_array_equal(lin, ned_to_enu(f.command[k]))
        assert d.twist.angular.x == d.twist.angular.y == d.twist.angular.z == 0.0
    for _, message, d in topics["/follower/equilibrium"]:
        k = step[message.log_time]
        assert d.header.frame_id == "map"
        np.testing.assert_array_equal(
            [d.point.x, d.point.y, d.point.z], ned_to_enu(f.equilibrium[k])
        )


def test_mcap_stamps_are_sim_time(
    result: SimResult, mcap_messages: list[tuple[Any, Any, Any, Any]]
) -> None:
    log_times = [m.log_time for _, _, m, _ in mcap_messages]
    assert log_times == sorted(log_times)
    for _, _, message, d in mcap_messages:
        assert message.publish_time == message.log_time
        assert d.header.stamp.sec * 1_000_000_000 + d.header.stamp.nanosec == message.log_time
        assert 0 <= d.header.stamp.nanosec < 1_000_000_000
    for name in result.names:
        odom = _by_topic(mcap_messages)[f"/{name}/odom"]
        t = np.array([m.log_time for _, m, _ in odom]) * 1e-9
        np.testing.assert_allclose(t, result.time, rtol=0.0, atol=1e-9)
        assert np.all(np.diff(t) > 0)


def test_mcap_every_n(result: SimResult, tmp_path: Path) -> None:
    path = logs.write_mcap(result, tmp_path / "sparse.mcap", every_n=40)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        counts = {
            summary.channels[cid].topic: n
            for cid, n in summary.statistics.channel_message_counts.items()
        }
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        times = [m.log_time for _, _, m, _ in reader.iter_decoded_messages(topics=["/leader/odom"])]
    expected = len(range(0, len(result.time), 40))
    assert counts["/leader/odom"] == counts["/follower/odom"] == expected
    assert times == [round(k * result.dt * 1e9) for k in range(0, len(result.time), 40)]
    assert metadata["flexfollow"]["bodies"] == "leader,follower"
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="every_n"):
            logs.write_mcap(result, tmp_path / "bad.mcap", every_n=bad)  # type: ignore[arg-type]


def _plain(value: Any) -> Any:
    """A decoded ROS 2 message as the nested dicts the reference encoder takes."""
    if hasattr(value, "__slots__"):
        return {k: _plain(getattr(value, k)) for k in value.__slots__}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def test_mcap_bytes_equal_the_reference_cdr_encoder(
    mcap_messages: list[tuple[Any, Any, Any, Any]],
) -> None:
    from mcap_ros2._dynamic import serialize_dynamic

    defs = {
        "nav_msgs/msg/Odometry": logs.ODOMETRY_MSGDEF,
        "geometry_msgs/msg/TwistStamped": logs.TWIST_STAMPED_MSGDEF,
        "geometry_msgs/msg/PointStamped": logs.POINT_STAMPED_MSGDEF,
    }
    encoders = {name: serialize_dynamic(name, text)[name] for name, text in defs.items()}
    seen = set()
    for schema, _, message, decoded in mcap_messages:
        assert encoders[schema.name](_plain(decoded)) == message.data, schema.name
        seen.add(schema.name)
    assert seen == set(defs)


def test_mcap_stamps_start_at_start_ns(result: SimResult, tmp_path: Path) -> None:
    start = 1_714_564_800_250_000_000  # 2024-05-01T12:00:00.25Z
    path = logs.write_mcap(result, tmp_path / "utc.mcap", every_n=100, start_ns=start)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        odom = list(reader.iter_decoded_messages(topics=["/leader/odom"]))
    stamps = [d.header.stamp.sec * 1_000_000_000 + d.header.stamp.nanosec for *_, d in odom]
    assert stamps == [m.log_time for _, _, m, _ in odom]
    assert stamps == [start + round(k * result.dt * 1e9) for k in range(0, len(result.time), 100)]
    with pytest.raises(ValueError, match="start_ns must be a non-negative integer"):
        logs.write_mcap(result, tmp_path / "bad.mcap", start_ns=-1)


# The ROS 2 Humble field lists (type, name) of every type the logs use.
HUMBLE: dict[str, list[tuple[str, ...]]] = {
    "nav_msgs/Odometry": [
        ("std_msgs/Header", "header"),
        ("string", "child_frame_id"),
        ("geometry_msgs/PoseWithCovariance", "pose"),
        ("geometry_msgs/TwistWithCovariance", "twist"),
    ],
    "geometry_msgs/TwistStamped": [("std_msgs/Header", "header"), ("geometry_msgs/Twist", "twist")],
    "geometry_msgs/PointStamped": [("std_msgs/Header", "header"), ("geometry_msgs/Point", "point")],
    "std_msgs/Header": [("builtin_interfaces/Time", "stamp"), ("string", "frame_id")],
    "builtin_interfaces/Time": [("int32", "sec"), ("uint32", "nanosec")],
    "geometry_msgs/PoseWithCovariance": [("geometry_msgs/Pose", "pose"),
                                         ("float64[36]", "covariance")],
    "geometry_msgs/Pose": [("geometry_msgs/Point", "position"),
                           ("geometry_msgs/Quaternion", "orientation")],
    "geometry_msgs/Point": [("float64", "x"), ("float64", "y"), ("float64", "z")],
    # Humble's Quaternion has defaults: the identity (w = 1).
    "geometry_msgs/Quaternion": [("float64", "x", "0"), ("float64", "y", "0"),
                                 ("float64", "z", "0"), ("float64", "w", "1")],
    "geometry_msgs/TwistWithCovariance": [("geometry_msgs/Twist", "twist"),
                                          ("float64[36]", "covariance")],
    "geometry_msgs/Twist": [("geometry_msgs/Vector3", "linear"),
                            ("geometry_msgs/Vector3", "angular")],
    "geometry_msgs/Vector3": [("float64", "x"), ("float64", "y"), ("float64", "z")],
}  # fmt: skip


def _parse_msgdef(main: str, text: str) -> dict[str, list[tuple[str, ...]]]:
    """Field lines (type, name[, default]) per type of a concatenated msgdef."""
    out: dict[str, list[tuple[str, ...]]] = {}
    for i, block in enumerate(text.split("=" * 80 + "\n")):
        lines = [ln for ln in block.splitlines() if ln.strip() and not ln.startswith("#")]
        name = main
        if i:
            assert lines[0].startswith("MSG: ")
            name, lines = lines[0][5:], lines[1:]
        out[name] = [tuple(ln.split()) for ln in lines]
    return out


@pytest.mark.parametrize(
    ("main", "text", "types"),
    [
        ("nav_msgs/Odometry", logs.ODOMETRY_MSGDEF, 10),
        ("geometry_msgs/TwistStamped", logs.TWIST_STAMPED_MSGDEF, 5),
        ("geometry_msgs/PointStamped", logs.POINT_STAMPED_MSGDEF, 4),
    ],
)
def test_msgdefs_match_humble(main: str, text: str, types: int) -> None:
    parsed = _parse_msgdef(main, text)
    assert len(parsed) == types  # every dependency once, nothing else
    for name, fields in parsed.items():
        assert fields == HUMBLE[name], name


def test_mcap_written_in_blocks_holds_the_same_messages(
    result: SimResult, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def messages(path: Path) -> list[tuple[str, int, bytes]]:
        with path.open("rb") as f:
            return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(f).iter_messages()]

    whole = messages(logs.write_mcap(result, tmp_path / "one.mcap", every_n=3))
    monkeypatch.setattr(logs, "_MCAP_BLOCK", 7)
    assert messages(logs.write_mcap(result, tmp_path / "blocks.mcap", every_n=3)) == whole


def test_ros_names_are_valid_distinct_tokens() -> None:
    names = ["Leader UAV", "usv-2", "usv_2", "2nd", "a__b", "é", "ok"]
    got = logs.ros_names(names)
    token = __import__("re").compile(r"^[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*$")
    assert all(token.match(t) for t in got.values()), got
    assert len(set(got.values())) == len(names)
    assert got["Leader UAV"] == "Leader_UAV" and got["2nd"] == "v_2nd" and got["ok"] == "ok"
    assert got["usv_2"] == "usv_2" and got["usv-2"] == "usv_2_2"  # a token keeps its own name
    assert logs.ros_names(list(reversed(names))) == got  # whatever the order


def test_mcap_topics_of_names_ros_does_not_allow(result: SimResult, tmp_path: Path) -> None:
    """Regression (a new user): a vehicle named "Leader UAV" gave the topic
    "/Leader UAV/odom", which ROS 2 refuses (ros2 bag cannot replay it)."""
    rename = {"leader": "Leader UAV", "follower": "follower-a"}
    tracks = tuple(
        dataclasses.replace(t, name=rename[t.name], leader=rename.get(t.leader or "", t.leader))
        for t in result.tracks
    )
    named = dataclasses.replace(result, names=tuple(rename[n] for n in result.names), tracks=tracks)
    path = logs.write_mcap(named, tmp_path / "run.mcap", every_n=50)
    with path.open("rb") as f:
        reader = make_reader(f)
        topics = {c.topic for c in reader.get_summary().channels.values()}
        meta = next(iter(reader.iter_metadata())).metadata
    with path.open("rb") as f:
        decoded = make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=["/Leader_UAV/odom"]
        )
        frames = {message.child_frame_id for _, _, _, message in decoded}
    assert topics == {
        "/Leader_UAV/odom", "/Leader_UAV/cmd_vel",
        "/follower_a/odom", "/follower_a/cmd_vel", "/follower_a/equilibrium",
    }  # fmt: skip
    assert frames == {"Leader_UAV/base_link"}
    assert meta["bodies"] == "Leader UAV,follower-a"
    assert json.loads(meta["ros_names"]) == {"Leader UAV": "Leader_UAV", "follower-a": "follower_a"}
