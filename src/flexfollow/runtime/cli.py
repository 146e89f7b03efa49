"""The runtime's commands: ``follow``, ``sim-vehicle`` and ``publish-leader``.

Registered on the main ``flexfollow`` app by :func:`register`. pymavlink is
imported only when a command runs, so the rest of the command line works
without the ``runtime`` extra.
"""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer


def _on_signals(stop: threading.Event) -> None:
    def handler(signum: int, frame: FrameType | None) -> None:
        del signum, frame
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _floats(text: str, n: tuple[int, ...], what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(
            f"{what}: expected comma-separated numbers, got {text!r}"
        ) from None
    if len(values) not in n:
        raise typer.BadParameter(
            f"{what}: expected {' or '.join(map(str, n))} numbers, got {text!r}"
        )
    return values


def _missing_runtime() -> None:
    try:
        import pymavlink  # noqa: F401
    except ImportError:
        typer.echo(
            "error: the runtime needs pymavlink and its peers: pip install "
            "'flexfollow[runtime]', or in a clone of the repository "
            "pip install -c constraints.txt '.[runtime]'",
            err=True,
        )
        raise typer.Exit(code=2) from None


def follow(
    config: Annotated[Path, typer.Argument(help="Node configuration (TOML), docs/runtime.md.")],
    check: Annotated[bool, typer.Option("--check", help="Validate the file and exit.")] = False,
) -> None:
    """Run the follower node: leader reports in, velocity set-points out, until SIGINT/SIGTERM."""
    _missing_runtime()
    from flexfollow.runtime import config as cfg
    from flexfollow.runtime.node import FollowNode, configure_logging

    try:
        conf = cfg.load(config)
    except cfg.ConfigError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from None
    if check:
        typer.echo(f"ok {config}")
        return
    configure_logging()
    node = FollowNode(conf)
    _on_signals(node.stop_event)
    node.run()


def sim_vehicle(
    model: Annotated[
        str, typer.Option(help="Simulator model: otter, simple_marine, multirotor, remus100, …")
    ] = "otter",
    url: Annotated[
        str, typer.Option(help="MAVLink link (pymavlink form).")
    ] = "udpin:127.0.0.1:14551",
    sysid: Annotated[int, typer.Option(help="MAVLink system id.")] = 1,
    home: Annotated[
        str, typer.Option(help="LAT,LON[,ALT] of the NED origin.")
    ] = "-35.363261,149.165230,584",
    start: Annotated[str, typer.Option(help="Start position N,E[,D] [m] about home.")] = "0,0",
    heading: Annotated[float, typer.Option(help="Start heading [deg].")] = 0.0,
    speedup: Annotated[float, typer.Option(help="Simulated seconds per wall second.")] = 1.0,
    duration: Annotated[
        float | None, typer.Option(help="Stop after this many simulated seconds.")
    ] = None,
    armed: Annotated[bool, typer.Option(help="Start armed.")] = False,
    mode: Annotated[str, typer.Option(help="Start mode: manual, hold, guided, rtl.")] = "manual",
) -> None:
    """A simulator model behind a MAVLink face that behaves like ArduPilot in GUIDED."""
    _missing_runtime()
    from flexfollow.runtime.mav import Mode
    from flexfollow.runtime.sim_vehicle import SimVehicle, SimVehicleConfig

    h = _floats(home, (2, 3), "--home")
    s = _floats(start, (2, 3), "--start")
    try:
        conf = SimVehicleConfig(
            model=model,
            url=url,
            sysid=sysid,
            home=(h[0], h[1], h[2] if len(h) == 3 else 0.0),
            start=(s[0], s[1], s[2] if len(s) == 3 else 0.0),
            heading_deg=heading,
            speedup=speedup,
            armed=armed,
            mode=Mode(mode),
        )
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from None
    vehicle = SimVehicle(conf)
    stop = threading.Event()
    _on_signals(stop)
    try:
        vehicle.run(duration, stop=stop)
    finally:
        vehicle.close()
        c = vehicle.counters
        print(
            f"sim-vehicle: t={vehicle.t:.1f} s, set-points {c.setpoints} "
            f"(refused {c.setpoints_refused}, ignored {c.setpoints_ignored}), "
            f"timeouts {c.timeouts}",
            file=sys.stderr,
        )


def publish_leader(
    to: Annotated[
        list[str] | None, typer.Option("--to", help="MAVLink link to publish on (repeatable).")
    ] = None,
    nmea_to: Annotated[
        list[str] | None, typer.Option(help="HOST:PORT for NMEA 0183 GGA/RMC/VTG (repeatable).")
    ] = None,
    ais_to: Annotated[
        list[str] | None, typer.Option(help="HOST:PORT for AIS !AIVDM type 1 (repeatable).")
    ] = None,
    mmsi: Annotated[int, typer.Option(help="The leader's MMSI (AIS).")] = 0,
    zenoh_key: Annotated[
        str | None, typer.Option(help="FLEET/VEHICLE: publish flexfollow/FLEET/VEHICLE/state.")
    ] = None,
    zenoh_listen: Annotated[list[str] | None, typer.Option(help="Zenoh listen endpoint.")] = None,
    zenoh_connect: Annotated[list[str] | None, typer.Option(help="Zenoh connect endpoint.")] = None,
    legs: Annotated[str | None, typer.Option(help="SPEED@COURSE_DEG:DURATION_S,… legs.")] = None,
    track: Annotated[
        Path | None, typer.Option(help="Replay a track CSV (t,x,y[,z] or t,lat,lon[,alt]).")
    ] = None,
    scenario: Annotated[
        Path | None, typer.Option(help="Replay a body of this scenario file.")
    ] = None,
    circle: Annotated[
        str | None,
        typer.Option(help="RADIUS,SPEED: a clockwise circle from the start, heading north."),
    ] = None,
    body: Annotated[str, typer.Option(help="The scenario body to replay.")] = "leader",
    sysid: Annotated[int, typer.Option(help="The leader's MAVLink system id.")] = 2,
    message: Annotated[
        str, typer.Option(help="global_position_int, follow_target or both.")
    ] = "both",
    rate: Annotated[float, typer.Option(help="Publication rate [Hz].")] = 10.0,
    home: Annotated[
        str, typer.Option(help="LAT,LON[,ALT] of the NED origin.")
    ] = "-35.363261,149.165230,584",
    start: Annotated[str, typer.Option(help="Start N,E[,D] [m] about home (legs only).")] = "0,0",
    speedup: Annotated[float, typer.Option(help="Leader seconds per wall second.")] = 1.0,
    duration: Annotated[float | None, typer.Option(help="Stop after this many seconds.")] = None,
    signing_key_file: Annotated[
        Path | None, typer.Option(help="Sign with this MAVLink 2 key (64 hex digits).")
    ] = None,
) -> None:
    """Publish a simulated or replayed leader as GLOBAL_POSITION_INT and FOLLOW_TARGET."""
    _missing_runtime()
    from flexfollow.runtime import mav
    from flexfollow.runtime.publish import (
        LeaderMessage,
        LeaderPublisher,
        Legs,
        Motion,
        circle_from_start,
        from_scenario,
        from_track_csv,
        parse_legs,
    )

    if sum(x is not None for x in (legs, track, scenario, circle)) != 1:
        typer.echo("error: give exactly one of --legs, --track, --scenario, --circle", err=True)
        raise typer.Exit(code=2)
    h = _floats(home, (2, 3), "--home")
    ref = (h[0], h[1], h[2] if len(h) == 3 else 0.0)
    try:
        motion: Motion
        if legs is not None:
            s = _floats(start, (2, 3), "--start")
            motion = Legs(parse_legs(legs), (s[0], s[1], s[2] if len(s) == 3 else 0.0))
        elif circle is not None:
            radius, speed = _floats(circle, (2,), "--circle")
            motion = circle_from_start(radius, speed)
        elif track is not None:
            motion = from_track_csv(track, ref)
        else:
            assert scenario is not None
            motion = from_scenario(scenario, body)
        kind = LeaderMessage(message)
    except (ValueError, KeyError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from None
    conns = [mav.connect(u, source_system=sysid, source_component=1) for u in to or []]
    if signing_key_file is not None:
        from flexfollow.runtime.config import read_key

        try:
            key = read_key(signing_key_file)
        except ValueError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(code=2) from None
        for conn in conns:
            conn.setup_signing(key, sign_outgoing=True)
    zpub = None
    if zenoh_key is not None:
        from flexfollow.runtime.zenoh_io import ZenohPublisher, state_key

        fleet, _, name = zenoh_key.partition("/")
        try:
            zpub = ZenohPublisher(
                state_key(fleet, name), listen=zenoh_listen or (), connect=zenoh_connect or ()
            )
        except ValueError as exc:
            typer.echo(f"error: --zenoh-key: {exc}", err=True)
            raise typer.Exit(code=2) from None
    try:
        pub = LeaderPublisher(
            motion, conns, home=ref, message=kind, rate_hz=rate, speedup=speedup,
            nmea_to=nmea_to or (), ais_to=ais_to or (), mmsi=mmsi, zenoh=zpub,
        )  # fmt: skip
    except ValueError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=2) from None
    _on_signals(pub.stop_event)
    try:
        pub.run(duration)
    finally:
        pub.close()
        for conn in conns:
            conn.close()


def register(app: typer.Typer) -> None:
    """Add the runtime's commands to the ``flexfollow`` app."""
    app.command("follow")(follow)
    app.command("sim-vehicle")(sim_vehicle)
    app.command("publish-leader")(publish_leader)
