"""Build runnable worlds from a validated scenario.

:func:`build_world` turns a :class:`~flexfollow.scenario.schema.Scenario`
into a fresh :class:`~flexfollow.sim.world.World`; it is also the last layer
of validation (``flexfollow validate`` builds every variant), so everything
``run`` relies on is checked here: parts that construct, integration
stability and memory (:mod:`flexfollow.scenario.stability`).

**Seeds.** Every random process draws from its own stream
``numpy.random.SeedSequence(seed, spawn_key=(h(label₁), h(label₂), …))``,
h = the first 4 bytes of SHA-256 of the label, for the labels
(``environment``, ``current``), (``environment``, ``wind``) and
(``vehicles``, name, purpose) with purpose ``navigation_noise``, ``link``
or ``link_gnss``. A stream depends only on the seed and its labels: adding
a vehicle or reordering the file changes no other vehicle's noise, and the
same file and seed give a bit-identical run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from flexfollow.controller import Controller
from flexfollow.estimation import EstimatorConfig
from flexfollow.parameters import Formation, Limits, Profile, Repulsion, RepulsionKind
from flexfollow.registry import CONTROLLERS, VEHICLES, follower
from flexfollow.scenario.behaviours import steered, trajectory
from flexfollow.scenario.errors import ScenarioError
from flexfollow.scenario.fields import RESERVED_VARIANT
from flexfollow.scenario.schema import FollowConfig, LinkConfig, Scenario, VehicleConfig
from flexfollow.scenario.stability import (
    STEP_MARGIN,
    max_stable_step,
    memory_problem,
    output_every,
)
from flexfollow.sim.disturbances import GnssNoise, OceanCurrent, Wind
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.world import Body, FormationChange, SimResult, Tow, World
from flexfollow.vehicles.base import Vehicle

__all__ = ["build_world", "controller_for", "run", "seed_stream", "source_name"]


def source_name(scenario: Scenario) -> str:
    """The file name a scenario's errors start with."""
    name = getattr(scenario, "_source_name", None)
    if isinstance(name, str):
        return name
    return str(scenario.source) if scenario.source is not None else "<scenario>"


def seed_stream(seed: int, *labels: str) -> np.random.SeedSequence:
    """The seed sequence of one random process (see the module docstring)."""
    key = tuple(
        int.from_bytes(hashlib.sha256(label.encode("utf-8")).digest()[:4], "little")
        for label in labels
    )
    return np.random.SeedSequence(seed, spawn_key=key)


_T = TypeVar("_T")


def _attempt(
    problems: list[tuple[str, str]],
    where: str,
    make: Callable[[], _T],
    *,
    params_of: FollowConfig | None = None,
) -> _T | None:
    try:
        return make()
    except (ValueError, TypeError, OSError, ArithmeticError) as exc:
        text = str(exc)
        if params_of is not None:  # a parameter's own check: name its key
            for name in params_of.params:
                if f".{name} " in text or f"parameter {name!r}" in text:
                    where = f"{where}.params.{name}"
                    break
        problems.append((where, text))
        return None


def build_world(scenario: Scenario) -> World:
    """A fresh :class:`~flexfollow.sim.world.World` for one run of ``scenario``.

    Controllers, links and noise generators hold state, so every call builds
    new ones; the seeds come from ``scenario.scenario.seed`` (module docstring).

    Raises:
        ScenarioError: a part could not be built (e.g. a malformed track file),
            with the key path of the part.
    """
    seed = scenario.scenario.seed
    problems: list[tuple[str, str]] = []
    current: OceanCurrent | None = None
    wind: Wind | None = None
    env = scenario.environment
    if env is not None:
        if any(env.current_ned_mps) or env.current_walk_std_mps > 0.0:
            current = _attempt(
                problems,
                "environment",
                lambda: OceanCurrent.from_std(
                    env.current_ned_mps,
                    env.current_walk_std_mps,
                    env.current_time_constant_s,
                    seed=seed_stream(seed, "environment", "current"),
                ),
            )
        if any(env.wind_ned_mps) or env.wind_gust_std_mps > 0.0:
            wind = _attempt(
                problems,
                "environment",
                lambda: Wind.from_std(
                    env.wind_ned_mps,
                    env.wind_gust_std_mps,
                    env.wind_time_constant_s,
                    seed=seed_stream(seed, "environment", "wind"),
                ),
            )
    vehicles: dict[str, Vehicle] = {}
    bodies: list[Body] = []
    for v in scenario.vehicles:
        body = _body(scenario, v, seed, vehicles, problems)
        if body is not None:
            bodies.append(body)

    tows: list[Tow] = []
    current_speed = 0.0 if env is None else math.hypot(*env.current_ned_mps)
    for i, t in enumerate(scenario.tows):
        where = f"tows[{i}]"
        cable = _attempt(problems, where, t.cable)
        va, vb = vehicles.get(t.a), vehicles.get(t.b)
        if cable is None or va is None or vb is None:
            continue
        for end, veh in (("a", va), ("b", vb)):
            if not veh.planar:
                problems.append(
                    (
                        f"{where}.{end}",
                        f"{getattr(t, end)!r} is not a surface vehicle: the sweep "
                        "cable is a floating (planar) line",
                    )
                )
        speed = max(va.max_speed, vb.max_speed) + current_speed
        stable = cable.max_step(speed)
        if stable < scenario.scenario.step_s:
            problems.append(
                (
                    where,
                    f"the line is unstable at step_s = {scenario.scenario.step_s:g} s: up to "
                    f"{speed:.3g} m/s through the water RK4 needs a step ≤ {stable:.3g} s; lower "
                    "step_s or soften the line (stiffness_n, mass_per_length_kg_per_m)",
                )
            )
            continue
        bight = None if t.bight_ned is None else np.array(t.bight_ned)
        tow = _attempt(problems, where, lambda: Tow(t.a, t.b, cable, bight=bight))  # noqa: B023
        if tow is not None:
            tows.append(tow)

    if not problems:
        _check_run(scenario, vehicles, len(tows), problems)
    world: World | None = None
    if not problems:
        world = _attempt(
            problems,
            "",
            lambda: World(
                bodies, dt=scenario.scenario.step_s, current=current, wind=wind, tows=tows
            ),
        )
    if problems or world is None:
        variant = scenario.variant_name
        raise ScenarioError(
            source_name(scenario),
            problems,
            context=None if variant == RESERVED_VARIANT else f"variant {variant!r}",
        )
    return world


def run(scenario: Scenario) -> SimResult:
    """Build a world for ``scenario`` and run it for ``scenario.duration_s``."""
    return build_world(scenario).run(scenario.scenario.duration_s)


def _body(
    sc: Scenario,
    v: VehicleConfig,
    seed: int,
    vehicles: dict[str, Vehicle],
    problems: list[tuple[str, str]],
) -> Body | None:
    where = f"vehicles[{v.name}]"
    n_before = len(problems)
    if v.prescribed:
        assert v.behaviour is not None
        beh = v.behaviour
        traj = _attempt(
            problems, f"{where}.behaviour", lambda: trajectory(beh, v.position_ned_m, sc.resolve)
        )
        if traj is None:
            return None
        return _attempt(problems, where, lambda: Body(v.name, trajectory=traj))

    assert v.model is not None
    factory = VEHICLES[v.model].factory
    vehicle = _attempt(problems, f"{where}.model", lambda: factory(v.command_delay_s))
    if vehicle is None:
        return None
    vehicles[v.name] = vehicle
    noise = None
    if v.navigation_noise is not None:
        nn = v.navigation_noise
        noise = _attempt(
            problems,
            f"{where}.navigation_noise",
            lambda: GnssNoise(
                nn.sigma_horizontal_m,
                nn.sigma_vertical_m,
                seed=seed_stream(seed, "vehicles", v.name, "navigation_noise"),
                time_constant=nn.time_constant_s,
            ),
        )
    controller: Controller | None
    link: LeaderLink | None = None
    schedule: tuple[FormationChange, ...] = ()
    f = v.follow
    if f is None:
        assert v.behaviour is not None
        beh = v.behaviour
        controller = _attempt(problems, f"{where}.behaviour", lambda: steered(beh))
    else:
        controller = _attempt(
            problems, f"{where}.follow", lambda: controller_for(f, vehicle), params_of=f
        )
        if f.link is not None:
            cfg = f.link
            link = _attempt(problems, f"{where}.follow.link", lambda: _link(cfg, seed, v.name))
        sched = _attempt(problems, f"{where}.follow.schedule", lambda: _schedule(f))
        schedule = sched or ()
    if len(problems) > n_before or controller is None:
        return None
    return _attempt(
        problems,
        f"{where}.follow" if f is not None else where,
        lambda: Body(
            v.name,
            vehicle=vehicle,
            controller=controller,
            position=np.array(v.position_ned_m),
            heading=math.radians(v.heading_deg),
            speed=v.speed_mps,
            leader=None if f is None else f.leader,
            link=link,
            navigation_noise=noise,
            avoid=() if f is None else f.avoid,
            schedule=schedule,
        ),
    )


def _link(cfg: LinkConfig, seed: int, name: str) -> LeaderLink:
    noise = None
    if cfg.gnss_sigma_horizontal_m > 0.0 or cfg.gnss_sigma_vertical_m > 0.0:
        noise = GnssNoise(
            cfg.gnss_sigma_horizontal_m,
            cfg.gnss_sigma_vertical_m,
            seed=seed_stream(seed, "vehicles", name, "link_gnss"),
            time_constant=cfg.gnss_time_constant_s,
        )
    return LeaderLink(
        cfg.rate_hz,
        latency=cfg.latency_s,
        jitter=cfg.jitter_s,
        loss=cfg.loss,
        include_velocity=cfg.include_velocity,
        position_noise=noise,
        seed=seed_stream(seed, "vehicles", name, "link"),
        duplicate=cfg.duplicate,
        jitter_kind=cfg.jitter_kind,
        include_heading=cfg.include_heading,
        velocity_noise_std=cfg.velocity_noise_std_mps,
    )


def _schedule(f: FollowConfig) -> tuple[FormationChange, ...]:
    d, psi, phi = f.distance_m, f.bearing_deg, f.elevation_deg
    out = []
    for e in f.schedule:
        d = d if e.distance_m is None else e.distance_m
        psi = psi if e.bearing_deg is None else e.bearing_deg
        phi = phi if e.elevation_deg is None else e.elevation_deg
        out.append(FormationChange(Formation(d, psi, phi), time=e.time_s, leader_leg=e.leader_leg))
    return tuple(out)


def follow_limits(f: FollowConfig, vehicle: Vehicle) -> Limits:
    """The follower's speed limits: ``u_max_mps`` / ``u_min_mps``, else the model's."""
    return Limits(
        u_max=vehicle.max_speed if f.u_max_mps is None else f.u_max_mps,
        u_min=vehicle.min_speed if f.u_min_mps is None else f.u_min_mps,
    )


def controller_for(f: FollowConfig, vehicle: Vehicle) -> Controller:
    """The controller a follow table describes, from :data:`~flexfollow.registry.CONTROLLERS`.

    The formation and limits come from the table (``u_max_mps`` / ``u_min_mps``
    default to the model's); the parameters from ``params`` and the keys that
    are parameters (:meth:`FollowConfig.flat_params`). The project's law also
    gets the tables only it reads (repulsion, estimator, tolerance).
    """
    entry_name = f.entry_name
    entry = CONTROLLERS[entry_name]
    formation = Formation(f.distance_m, f.bearing_deg, f.elevation_deg)
    limits = follow_limits(f, vehicle)
    params = entry.checked(f.flat_params(), entry_name)
    if not f.is_flexfollow:
        seen = vehicle if f.planar is None else dataclasses.replace(vehicle, planar=f.planar)
        return entry.build(formation, limits, seen, params)
    rep = f.repulsion
    est = f.estimator
    return follower(
        formation,
        limits,
        vehicle,
        params,
        profile=Profile.PAPER if entry_name == "flexfollow_paper" else Profile.SLOT,
        planar=f.planar,
        repulsion=None
        if rep is None
        else Repulsion(rep.strength, RepulsionKind(rep.kind), rep.radius_m),
        estimator=EstimatorConfig(
            process_noise=est.process_noise_m2ps3,
            position_std=est.position_std_m,
            velocity_std=est.velocity_std_mps,
            gate_sigma=est.gate_sigma,
            max_acceleration=est.max_acceleration_mps2,
            restart_gap=f.timeout_s,
            adapt_noise=est.adapt_noise,
            noise_memory=est.noise_memory,
        ),
        tolerance=f.tolerance_m,
    )


def _check_run(
    sc: Scenario, vehicles: dict[str, Vehicle], n_tows: int, problems: list[tuple[str, str]]
) -> None:
    """Integration stability per vehicle model and the memory of the run
    (:mod:`flexfollow.scenario.stability`)."""
    step = sc.scenario.step_s
    for v in sc.vehicles:
        if v.name not in vehicles or v.model is None:
            continue
        limit = max_stable_step(v.model, v.command_delay_s, v.speed_mps)
        if step > limit:
            problems.append(
                (
                    "scenario.step_s",
                    f"{step:g} s is too coarse for {v.name!r} ({v.model}): its fastest mode "
                    f"needs step_s ≤ {limit:.3g} s for a stable RK4 step "
                    f"(×{STEP_MARGIN:g} margin); lower step_s",
                )
            )
    n_steps = round(sc.scenario.duration_s / step)
    bodies = [vehicles.get(v.name) for v in sc.vehicles]
    # at the output rate `flexfollow run` keeps by default (an explicit one is checked there)
    every = output_every(step, sc.scenario.duration_s, None)
    problem = memory_problem(
        n_steps, every, bodies, n_tows, "shorten duration_s or keep fewer vehicles"
    )
    if problem is not None:
        problems.append(("scenario.duration_s", problem))
