"""The stateful follower a vehicle runs: estimation + guidance law + failsafe.

Each :meth:`Follower.update` call

1. fuses the leader reports that arrived since the last call
   (:class:`~flexfollow.estimation.LeaderEstimator`),
2. predicts the leader to the control time (latency compensation),
3. decides the status: ``tracking`` (newest report younger than
   ``stale_after``), ``predicting`` (younger than ``timeout``) or ``lost``,
4. while not lost, evaluates :func:`~flexfollow.guidance.guidance` with the
   last valid leader direction and frame axis, and for
   ``feedforward="equilibrium"`` with v_E = v_l + d𝐃/dt (docs/guidance-law.md
   step 6, first-order filtered finite difference of 𝐃), for
   ``feedforward="slot"`` with v_E = v_l + ω_l × 𝐃 (G9s), the look-ahead
   along the leader or the slot (G7s) and the integral state c (G16),
5. turns the set-point ahead by ω_l·T_lead (G17) and attaches the slot
   acceleration ω_l × ν (G18),
6. while lost, applies the declared failsafe,
7. checks the command is finite and within u_max before it leaves.

Profiles (docs/guidance-law.md §8): ``"paper"`` is the paper's law exactly;
``"slot"`` (the default) switches on G7s, G9s, G16, G17 (when a lead time is
given, e.g. by :meth:`Follower.for_vehicle`), G18 and the estimator's turn
model. Each element is also a keyword of its own; None means "as the profile".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from flexfollow import _checks, defaults
from flexfollow.angles import wrap_pi
from flexfollow.controller import LeaderInput
from flexfollow.estimation import EstimatorConfig, LeaderEstimate, LeaderEstimator
from flexfollow.geometry import MAX_COORDINATE, MAX_VELOCITY, within
from flexfollow.guidance import (
    DEFAULT_STOPPED_SPEED,
    DirectionSource,
    Guidance,
    Phase,
    _guidance_one,
    _neighbour_list,
    formation_tolerance,
)
from flexfollow.parameters import (
    Feedforward,
    Formation,
    FrameKind,
    Gains,
    IntegralAction,
    Limits,
    LookAhead,
    Profile,
    Repulsion,
    VehicleResponse,
    loop_time_constant,
)
from flexfollow.safety import SafetyConfig, SafetyLayer
from flexfollow.state import (
    Command,
    Failsafe,
    FollowerStatus,
    LeaderMeasurement,
    SafetyAction,
    VehicleState,
)

if TYPE_CHECKING:
    from flexfollow.vehicles.base import Vehicle

FloatArray = _checks.FloatArray


def profile_defaults(profile: Profile) -> dict[str, Any]:
    """The defaults of the Follower keywords that depend on the profile, written
    once: the Follower takes them for an argument left None, the registry
    (:mod:`flexfollow.registry`) shows and tunes around them. ``integral`` is
    whether the cross-track integral action is on."""
    slot = profile is Profile.SLOT
    return {
        "feedforward": Feedforward.SLOT if slot else Feedforward.LEADER,
        "lookahead": LookAhead.SLOT if slot else LookAhead.LEADER,
        "integral": slot,
        "acceleration_feedforward": slot,
        "intercept": False,
        "drop_back": slot,
        "crab": slot,
        "no_astern": slot,
        "go_around_intercept": slot,
    }


MAX_LEAD_ANGLE = 1.0
"""|ω T_lead| [rad] limit of the lead (G17), 57°: the inverse of a lag τ demands
ω τ, which a sharp turn makes absurd for a slow heading loop (the AUV,
T_lead ≈ 33 s: 0.1 rad/s would ask for 190°)."""


TURN_AROUND_FACTOR = 3.0
"""T_180 = 3 τ_χ [s]: the time a heading-steered vehicle takes to turn round (G24);
a first-order course response settles within 5 % in three time constants."""
DROP_BACK_COURSE = math.radians(60.0)
"""[rad] the largest angle between the demanded course and t̂ while dropping back (G24)."""
DROP_BACK_TURN = 0.25
"""[rad] how far the leader may turn while the follower drops back (G24): |ω| T_drop ≤ this."""
CRAB_TIME_CONSTANT = 5.0
"""τ_β [s] of the low-pass on the measured crab angle (G25): long against the
navigation's velocity noise (0.05 m/s at 1.5 m/s is 2° per sample, 0.3° after
50 samples at 10 Hz), short against the integrator's T_i (≈ 100 s on the AUV)."""
CRAB_MIN_SPEED = 0.3
"""[m/s] below this speed over ground the course is noise: the crab estimate is held (G25)."""
CRAB_TURN_RATE = 0.02
"""[rad/s] while the heading turns faster the estimate is held (G25): the velocity
lags the heading in a turn, which is no current (the AUV's 38 m circle turns at
0.04 rad/s)."""
CRAB_MAX = math.radians(45.0)
"""[rad] the largest crab angle learnt (G25): a current at 70 % of the speed through
water. A larger χ − ψ is no crab to compensate (a vessel going astern, or drifting
in a current faster than it moves through the water): the estimate is held."""
CREEP_RELEASE = 5.0
"""[s] a held leader (G23) that keeps above v_lo this long counts as moving
again, even below v_hi: the estimator's ringing after a stop lasts 1-2 s."""
RATE_MIN_DT = 1e-6
"""[s] the shortest interval a finite difference is taken over (d𝐃/dt of
feedforward="equilibrium"): over a shorter one (two calls a rounding error
apart) it measures nothing and could overflow, so the difference waits for
the next call and spans both intervals."""


def _reach(gains: Gains, formation: Formation) -> float:
    """How far out a go-around aims (:meth:`flexfollow.safety.GoAround.shape`):
    the law's look-ahead Δ_E = k_0 + k_l, so the way round the leader and not
    the look-ahead sets the direction, but at most 2 D (a longer aim runs a slow
    turner far out of the formation: the AUV on the MOOS-like turn, 19 -> 48 m)."""
    return min(gains.k0 + gains.kl, 2.0 * formation.distance)


class Follower:
    """The paper's follower as a controller: ``update(t, own, leader) -> Command``.

    Args:
        formation, gains, limits: the law's parameters (changeable at run
            time with :meth:`set_formation`, :meth:`set_gains`).
        planar: surface vehicle (z ignored).
        frame: ``"course"`` or ``"velocity"`` leader frame.
        repulsion: collision-avoidance field (paper eq. 14), or None.
        feedforward: ``"leader"`` (v_E = v_l, the paper), ``"equilibrium"``
            (v_l + filtered d𝐃/dt) or ``"slot"`` (v_l + ω_l × 𝐃); None: the
            profile's (paper: leader, slot: slot).
        feedforward_time_constant: τ_f [s] of the first-order filter on d𝐃/dt.
        timeout: [s] without leader data after which the leader is lost
            (3 s, as ArduPilot FOLL_TIMEOUT and PX4 Follow-Target use).
        stale_after: [s] after which the status is ``predicting``.
        failsafe: ``"stop"``, ``"hold"`` or ``"continue"`` while lost.
        estimator: tuning of the leader filter (its restart gap defaults to
            ``timeout``).
        stopped_speed: v_lo [m/s].
        restart_speed: v_hi [m/s] ≥ v_lo: once the leader's estimated speed
            has fallen below v_lo, its last course is held until the speed
            exceeds v_hi (G23), so the estimator's overshoot when a leader
            stops abruptly cannot swing the formation round. None: the
            profile's (slot: 2 v_lo; paper: v_lo, no hysteresis).
        tolerance: ε_f [m] of the formation phase.
        profile: ``"paper"`` (the paper's law, bit for bit) or ``"slot"``
            (the default profile, docs/guidance-law.md §8).
        lookahead: ``"leader"`` (F = E + Δ t̂) or ``"slot"`` (F = E + Δ
            unit(v_E)); None: the profile's.
        integral: an :class:`IntegralAction`, True (its defaults) or False
            (none); None: the profile's (slot: ``IntegralAction()``).
        acceleration_feedforward: attach the slot acceleration ω_l × ν to the
            command (G18); None: the profile's (slot: on).
        lead_time: T_lead [s] ≥ 0 by which the set-point is turned ahead in a
            turn (G17). None: ``response.lead_time`` in the slot profile when a
            response is given, else 0.
        intercept: far from E, look ahead by the slot's travel until an
            intercept at u_max (G22; with ``lookahead="slot"``); None: the profile's.
        response: the vehicle's response (:meth:`for_vehicle` passes it). The
            slot profile uses it for the lead time and, near a stopped leader,
            to keep the closing loop slower than the course loop (G19).
        drop_back: a follower that steers its heading (``response`` with a course
            time constant) and finds itself ahead of E slows down and lets the
            leader pass instead of turning round, when that is quicker and the
            leader keeps its course meanwhile (G24); None: the profile's (slot: on).
        crab: compensate the crab angle β = χ − ψ (course over ground minus
            heading, low-passed) by turning the set-point by −β, for an
            autopilot that steers its heading to the set-point
            (``response.steers_heading``; G25); None: the profile's (slot: on).
            Without such a response it does nothing.
        no_astern: while the leader is stopped (G23), drop the part of ν against
            the held course for a small correction (near the slot, off the
            leader's track), so that a follower that steers its course does not
            turn round and back again when the leader sets off (G26); only for a
            follower that can stop (u_min = 0) whose response turns round, 3 τ_χ,
            more slowly than the loop near a stopped leader, K = 2 τ_χ' + 4 τ_d
            (G19, G20). None: the profile's (slot: on).
        go_around_intercept: during a go-around (docs/safety.md §5), steer the
            intercept course (G22) to the via point, which moves with the
            leader, instead of chasing it (G27; with ``lookahead="slot"``);
            only for a follower that turns round, 3 τ_χ, no more slowly than
            its loop near a stopped leader closes an error, 2 τ_χ' + 4 τ_d
            (the complement of G26's slow-turner test), or that has no
            ``response`` to say otherwise. None: the profile's (slot: on).
        safety: the safety layer (keep-out filter and go-around,
            docs/safety.md): a :class:`~flexfollow.safety.SafetyConfig`, False
            for none, or None for the profile's (slot:
            ``SafetyConfig.for_formation(formation, limits, response)``; paper: none).
    """

    accepts_neighbours = True

    def __init__(
        self,
        formation: Formation,
        gains: Gains,
        limits: Limits,
        *,
        planar: bool = False,
        frame: FrameKind | str = FrameKind.COURSE,
        repulsion: Repulsion | None = None,
        feedforward: Feedforward | str | None = None,
        feedforward_time_constant: float = 1.0,
        timeout: float = defaults.TIMEOUT,
        stale_after: float = defaults.STALE_AFTER,
        failsafe: Failsafe | str = Failsafe.STOP,
        estimator: EstimatorConfig | None = None,
        stopped_speed: float = DEFAULT_STOPPED_SPEED,
        restart_speed: float | None = None,
        tolerance: float | None = None,
        profile: Profile | str = Profile.SLOT,
        lookahead: LookAhead | str | None = None,
        integral: IntegralAction | bool | None = None,
        acceleration_feedforward: bool | None = None,
        lead_time: float | None = None,
        response: VehicleResponse | None = None,
        intercept: bool | None = None,
        safety: SafetyConfig | bool | None = None,
        drop_back: bool | None = None,
        crab: bool | None = None,
        no_astern: bool | None = None,
        go_around_intercept: bool | None = None,
    ) -> None:
        self.profile = _checks.choice("Follower.profile", profile, Profile)
        slot = self.profile is Profile.SLOT
        given = profile_defaults(self.profile)
        if feedforward is None:
            feedforward = given["feedforward"]
        if lookahead is None:
            lookahead = given["lookahead"]
        self.lookahead = _checks.choice("Follower.lookahead", lookahead, LookAhead)
        self.intercept = _flag("intercept", intercept, given["intercept"])
        if integral is None:
            integral = given["integral"]
        if isinstance(integral, bool):
            integral = IntegralAction() if integral else None
        if not (integral is None or isinstance(integral, IntegralAction)):
            raise TypeError(
                f"Follower: integral must be an IntegralAction, a bool or None, got {integral!r}"
            )
        self.integral: IntegralAction | None = integral
        self.acceleration_feedforward = _flag(
            "acceleration_feedforward", acceleration_feedforward, given["acceleration_feedforward"]
        )
        if response is not None and not isinstance(response, VehicleResponse):
            raise TypeError(f"Follower: response must be a VehicleResponse, got {response!r}")
        self.response = response
        if lead_time is None:
            lead_time = response.lead_time if (slot and response is not None) else 0.0
        self.lead_time = _checks.between("Follower.lead_time", lead_time, 0.0, 600.0)
        # (G19) k_s near a stopped leader: the pursuit of E turns the follower at
        # ~u/|l| = 1/K_∥, which must stay below its course bandwidth.
        self._ks_stopped: float | None = None
        # (G23) a vehicle that steers its heading keeps its bow along the held
        # course while the leader is stopped; one that moves any way pursues E
        self._hold_pursuit = response is None or response.course_time_constant is None
        self.drop_back = _flag("drop_back", drop_back, given["drop_back"])
        self.crab = _flag("crab", crab, given["crab"])
        self.no_astern = _flag("no_astern", no_astern, given["no_astern"])
        self.go_around_intercept = _flag(
            "go_around_intercept", go_around_intercept, given["go_around_intercept"]
        )
        self._crab_on = self.crab and response is not None and response.steers_heading
        # T_180 (G24, G26): how long a follower that steers its course takes to turn round
        turn_180 = (
            None
            if response is None or response.course_time_constant is None
            else TURN_AROUND_FACTOR * response.course_time_constant
        )
        self._turn_180 = turn_180 if self.drop_back else None
        self._speed_lead = 0.0
        if slot and response is not None:
            self._speed_lead = response.speed_lead_time
            self._ks_stopped = limits.u_max * loop_time_constant(
                response.course_lag, response.command_delay
            )
        self.set_formation(formation)
        self.set_gains(gains)
        if not isinstance(limits, Limits):
            raise TypeError(f"Follower: limits must be a Limits, got {type(limits).__name__}")
        if repulsion is not None and not isinstance(repulsion, Repulsion):
            raise TypeError(f"Follower: repulsion must be a Repulsion, got {repulsion!r}")
        self.limits = limits
        # A slow turner turns round (T_180) more slowly than its loop near a
        # stopped leader closes an error (K_stop = 2 τ_χ' + 4 τ_d)
        slow_turner = bool(
            response is not None
            and turn_180 is not None
            and turn_180 > loop_time_constant(response.course_lag, response.command_delay)
        )
        # (G26) for a slow turner that can wait (u_min = 0)
        self._bow_hold = self.no_astern and slow_turner and limits.u_min <= 0.0
        # (G27) for any other: it can steer the intercept course it is given
        self._intercept_round = self.go_around_intercept and not slow_turner
        self.planar = bool(planar)
        self.frame = _checks.choice("Follower.frame", frame, FrameKind)
        self.repulsion = repulsion
        self.feedforward = _checks.choice("Follower.feedforward", feedforward, Feedforward)
        self.feedforward_time_constant = _checks.at_least(
            "Follower.feedforward_time_constant", feedforward_time_constant, 0.0
        )
        self.timeout = _checks.at_least("Follower.timeout", timeout, 0.0, strict=True)
        self.stale_after = _checks.between("Follower.stale_after", stale_after, 0.0, self.timeout)
        self.failsafe = _checks.choice("Follower.failsafe", failsafe, Failsafe)
        self.stopped_speed = _checks.at_least(
            "Follower.stopped_speed", stopped_speed, 0.0, strict=True
        )
        if restart_speed is None:
            restart_speed = 2.0 * self.stopped_speed if slot else self.stopped_speed
        self.restart_speed = _checks.between(
            "Follower.restart_speed", restart_speed, self.stopped_speed, MAX_VELOCITY
        )
        self.tolerance = (
            None if tolerance is None else _checks.at_least("Follower.tolerance", tolerance, 0.0)
        )
        if estimator is None:
            estimator = EstimatorConfig(restart_gap=self.timeout)
        if not isinstance(estimator, EstimatorConfig):
            raise TypeError(f"Follower: estimator must be an EstimatorConfig, got {estimator!r}")
        if estimator.turn_model is None or estimator.track_jumps is None:
            estimator = replace(
                estimator,
                turn_model=slot if estimator.turn_model is None else estimator.turn_model,
                track_jumps=slot if estimator.track_jumps is None else estimator.track_jumps,
            )
        self.estimator = LeaderEstimator(estimator)
        self._uses_turn = (
            self.feedforward is Feedforward.SLOT
            or self.acceleration_feedforward
            or self.lead_time > 0
        )
        if safety is None:
            safety = slot
        if safety is True:
            safety = SafetyConfig.for_formation(formation, limits, response)
        if safety is not False and not isinstance(safety, SafetyConfig):
            raise TypeError(
                f"Follower: safety must be a SafetyConfig, a bool or None, got {safety!r}"
            )
        self.safety = None if safety is False else SafetyLayer(safety, limits, planar=self.planar)
        """The safety layer (its counters: ``filtered``, ``go_around``, ``infeasible``)."""
        self.non_finite_commands = 0
        """How often the final check replaced a non-finite command (should stay 0)."""
        self.out_of_range_states = 0
        """How often the own state lay beyond the physical range (failsafe applied)."""
        self.reset()

    # -- run-time changes ---------------------------------------------------
    def set_formation(self, formation: Formation) -> None:
        """Change D, Ψ, Φ; the d𝐃/dt estimate is not differentiated across the jump."""
        if not isinstance(formation, Formation):
            raise TypeError(f"formation must be a Formation, got {type(formation).__name__}")
        self.formation = formation
        self._prev_d: FloatArray | None = None
        self._c = [0.0, 0.0, 0.0]  # the integral state (G16) restarts with each reference
        self._prev_l: float | None = None
        self._closing = 0.0
        self._hold = math.inf

    def set_gains(self, gains: Gains) -> None:
        if not isinstance(gains, Gains):
            raise TypeError(f"gains must be a Gains, got {type(gains).__name__}")
        self.gains = gains
        self._c = [0.0, 0.0, 0.0]
        self._hold = math.inf

    @classmethod
    def for_vehicle(
        cls,
        formation: Formation,
        limits: Limits,
        vehicle: Vehicle,
        *,
        cruise_speed: float | None = None,
        **kwargs: Any,
    ) -> Follower:
        """A follower with the gains, lead time and planarity of ``vehicle``
        (:meth:`Gains.for_vehicle` and ``VehicleResponse.lead_time``).

        ``cruise_speed`` is the leader's expected speed (default u_max/2);
        any other keyword goes to the constructor and overrides these.
        """
        response = vehicle.response
        gains = Gains.for_vehicle(response, cruise_speed, u_max=limits.u_max)
        kwargs.setdefault("planar", vehicle.planar)
        kwargs.setdefault("response", response)
        return cls(formation, gains, limits, **kwargs)

    def reset(self) -> None:
        """Forget the leader and all memory (counters are kept)."""
        self.estimator.reset()
        self._last_t: float | None = None
        self._last_dir: FloatArray | None = None
        self._last_fwd: FloatArray | None = None
        self._leader_stopped = False
        self._creep = 0.0
        self._prev_d = None
        self._d_dot = np.zeros(3)
        self._d_span = 0.0  # [s] since _prev_d (_update_d_dot)
        self._last_nu = np.zeros(3)
        self._last_course = 0.0
        self._last_leader_velocity: FloatArray | None = None
        self._c = [0.0, 0.0, 0.0]
        self._prev_l = None
        self._closing = 0.0
        self._hold = math.inf
        self._beta = 0.0  # the crab estimate (G25) [rad]
        if self.safety is not None:
            self.safety.reset()

    # -- the controller -----------------------------------------------------
    def update(
        self,
        t: float,
        own: VehicleState,
        leader: LeaderInput,
        *,
        neighbours: ArrayLike | Sequence[ArrayLike] = (),
    ) -> Command:
        """One control step at time ``t`` [s].

        Args:
            t: control time [s], non-decreasing between calls.
            own: the follower's own navigation state.
            leader: the leader reports that arrived since the last call (or None).
            neighbours: other vehicles' positions to repel from, (M, 3).

        Raises:
            ValueError: ``neighbours`` not of shape (M, 3) or not finite, whatever
                the follower's state (tracking, predicting or lost); nothing of
                the call is kept.
        """
        t = _checks.finite("Follower.update: t", t)
        if not isinstance(own, VehicleState):
            raise TypeError(f"Follower.update: own must be a VehicleState, got {own!r}")
        if self._last_t is not None and t < self._last_t:
            raise ValueError(
                f"Follower.update: t must not decrease, got t={t!r} after t={self._last_t!r}"
            )
        # one validation of the neighbours for the law and the safety layer alike
        nbs = _neighbour_list(neighbours)
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        for m in _as_list(leader):
            self.estimator.add(m)
        if not (within(own.position, MAX_COORDINATE) and within(own.velocity, MAX_VELOCITY)):
            # Own navigation beyond the physical range (geometry.MAX_COORDINATE): nothing
            # sensible can be computed from it. Count it and apply the failsafe.
            self.out_of_range_states += 1
            self._prev_d = None
            self._c = [0.0, 0.0, 0.0]
            return self._emit(t, self._failsafe_velocity(), FollowerStatus.LOST, None)
        if self._crab_on:
            self._update_crab(own, dt)

        est = self.estimator.predict(t)
        if est is not None and (
            est.age < -self.timeout
            or not (within(est.position, MAX_COORDINATE) and within(est.velocity, MAX_VELOCITY))
        ):
            # A report stamped further ahead of our clock than the timeout is corrupt:
            # it would make every genuine report "out of order" until the clock caught up.
            # An estimate that overflowed is no estimate either. Forget it: lost.
            self.estimator.reset()
            est = None
        if est is None or est.age > self.timeout:
            self._prev_d = None
            self._c = [0.0, 0.0, 0.0]
            nu, action = self._safe(t, own, self._failsafe_velocity(), None, nbs)
            return self._emit(t, nu, FollowerStatus.LOST, None, safety=action)
        status = (
            FollowerStatus.PREDICTING if est.age > self.stale_after else FollowerStatus.TRACKING
        )
        self._last_leader_velocity = est.velocity

        v_e = None
        if self.feedforward is Feedforward.EQUILIBRIUM:
            v_e = est.velocity + self._d_dot
        w = est.turn_rate if self._uses_turn else 0.0
        integ = self.integral
        gains = self.gains
        if self._ks_stopped is not None and self._ks_stopped > gains.ks:
            vx, vy, vz = est.velocity.tolist()
            sl = math.sqrt(vx * vx + vy * vy + (0.0 if self.planar else vz * vz))
            if sl < self.stopped_speed:  # (G19): blend towards k_s,stop as the leader stops
                frac = 1.0 - sl / self.stopped_speed
                gains = replace(gains, ks=gains.ks + frac * (self._ks_stopped - gains.ks))
        hold = self._hold_direction(est.velocity, dt)
        held = self._held_direction(hold, est.heading)
        formation = self.formation
        if self.safety is not None:  # go-around: the aim goes round the keep-out
            formation = self.safety.shape(
                t,
                own.position,
                est.position,
                est.velocity,
                formation,
                # while a stopped leader is held (G23) the law's frame, else its own
                course=(
                    math.atan2(float(held[1]), float(held[0]))
                    if (hold and held is not None)
                    else None
                ),
                reach=_reach(self.gains, self.formation),
            )
        going_round = formation is not self.formation  # the aim is a go-around's
        # guidance() on inputs this class has already validated (own and the
        # estimate are finite and in range, the rest is its own state): the
        # public entry's checks would cost a third of the call.
        along_slot = self.lookahead is LookAhead.SLOT
        g = _guidance_one(
            _vec(own.position),
            _vec(est.position),
            _vec(est.velocity),
            formation,
            gains,
            self.limits,
            planar=self.planar,
            velocity_frame=self.frame is FrameKind.VELOCITY,
            repulsion=self.repulsion,
            leader_heading=est.heading,
            neighbours=nbs,
            last_direction=None if held is None else _vec(held),
            last_forward=None if self._last_fwd is None else _vec(self._last_fwd),
            equilibrium_velocity=None if v_e is None else _vec(v_e),
            v_lo=self.stopped_speed,
            eps_f=formation_tolerance(formation) if self.tolerance is None else self.tolerance,
            along_slot=along_slot,
            # a stopped leader (G23): the offset learnt at speed does not apply
            integral_offset=None if (integ is None or hold) else _vec3(self._c),
            turn_rate=w if self.feedforward is Feedforward.SLOT else None,
            # (G27): round the keep-out, the intercept course to the via point
            intercept=(self.intercept or (self._intercept_round and going_round)) and along_slot,
            hold_direction=hold,
            hold_pursuit=self._hold_pursuit,
        )
        if g.direction_source is DirectionSource.VELOCITY:
            self._last_dir = g.leader_direction
        self._last_fwd = g.forward
        self._update_d_dot(g.formation_vector, dt)
        nu = g.velocity
        acc = None
        if w != 0.0 and self.lead_time > 0.0:  # (G17): turn ahead by ω T_lead, bounded
            angle = min(max(w * self.lead_time, -MAX_LEAD_ANGLE), MAX_LEAD_ANGLE)
            nu = _rotate_horizontal(nu, angle)
        sdot = est.speed_rate if self._uses_turn else 0.0
        tx, ty, tz = g.leader_direction.tolist()
        if sdot != 0.0 and self._speed_lead > 0.0 and _moving(est.velocity):
            # (G17): lead a speed change by ṡ T_lead,u along the leader's direction
            k = sdot * self._speed_lead
            nx, ny, nz = nu.tolist()
            nu = np.array([nx + k * tx, ny + k * ty, nz + (0.0 if self.planar else k * tz)])
        if self.acceleration_feedforward:  # (G18): a = ω ẑ × ν + ṡ t̂
            vx, vy, _ = nu.tolist()
            acc = np.array([-w * vy + sdot * tx, w * vx + sdot * ty, 0.0])
        if integ is not None:
            if going_round:  # l is to the aim
                self._prev_l = None
                self._hold = math.inf  # afterwards, hold as after a reference change
            elif hold:  # a stopped leader (G23): the offset learnt at speed is frozen
                self._prev_l = None
            else:
                self._update_integral(integ, g, dt, status)
        if hold and self._bow_hold and held is not None and not going_round:
            nu2 = self._no_astern(nu, g, own.position, est, held)  # (G26)
            if nu2 is not nu:
                nu, acc = nu2, None
        if self._turn_180 is not None and not hold:  # (G24): drop back, don't turn round
            nu2 = self._drop_back(nu, g, own.position, est, formation)
            if nu2 is not nu:
                nu, acc = nu2, None
        nu, action = self._safe(t, own, nu, est, nbs)
        if action is not SafetyAction.NONE:
            acc = None  # the slot's acceleration no longer describes the filtered demand
        return self._emit(t, nu, status, g, acceleration=acc, safety=action)

    # -- internals ----------------------------------------------------------
    def _drop_back(
        self,
        nu: FloatArray,
        g: Guidance,
        own_position: FloatArray,
        est: LeaderEstimate,
        formation: Formation,
    ) -> FloatArray:
        """(G24) ν without its component against the leader's course t̂, when the
        follower is a distance s ahead of E and dropping back at the leader's
        speed (less u_min) takes no longer than turning round twice and running
        back: s/(U − u_min) ≤ 2 T_180 + s/(u_max + U); the leader turns by at
        most :data:`DROP_BACK_TURN` meanwhile; and the follower is off the
        leader's track by at least R_go (it must not wait in front of the bow).
        The course demanded then stays within :data:`DROP_BACK_COURSE` of t̂
        (a forward component is kept) so the vehicle does not swing to the beam.
        Otherwise ν unchanged."""
        if self._turn_180 is None:
            return nu
        cross = _without_astern(nu, g.leader_direction)  # the cross-track part
        if cross is nu:  # nothing against t̂ (or no t̂)
            return nu
        tx, ty = float(g.leader_direction[0]), float(g.leader_direction[1])
        n_h = math.hypot(tx, ty)
        tx, ty = tx / n_h, ty / n_h
        ex, ey, _ = g.error.tolist()
        ahead = -(ex * tx + ey * ty)  # how far the follower is ahead of E [m]
        if ahead <= 0.0:
            return nu
        if _off_track(own_position, est.position, g.leader_direction) < self._go_radius():
            return nu
        vl = est.velocity
        u_l = float(vl[0]) * tx + float(vl[1]) * ty
        slack = u_l - self.limits.u_min
        if slack <= 1e-6:
            return nu
        t_drop = ahead / slack
        t_turn = 2.0 * self._turn_180 + ahead / (self.limits.u_max + u_l)
        if t_drop > t_turn or abs(est.turn_rate) * t_drop > DROP_BACK_TURN:
            return nu
        cx, cy, vz = cross.tolist()
        keep = math.hypot(cx, cy) / math.tan(DROP_BACK_COURSE)
        return np.array([cx + keep * tx, cy + keep * ty, vz])

    def _no_astern(
        self,
        nu: FloatArray,
        g: Guidance,
        own_position: FloatArray,
        est: LeaderEstimate,
        held: FloatArray,
    ) -> FloatArray:
        """(G26) ν less its component against the held course t̂, for a small
        correction only: the follower is near its slot (|l| < k_0 + k_l, the
        assembly or formation phase) and off the leader's track by at least R_go
        (it must not wait in front of the bow, as in G24). Otherwise ν unchanged:
        a follower still approaching turns round as it must. (Only for a follower
        that can stop, u_min = 0, and turns round slowly: ``_bow_hold``.)"""
        if g.phase is Phase.APPROACH:
            return nu
        if _off_track(own_position, est.position, held) < self._go_radius():
            return nu
        return _without_astern(nu, held)

    def _go_radius(self) -> float:
        """R_go: the safety layer's go-around radius, else D/2."""
        if self.safety is not None:
            return float(self.safety.config.go_around_radius)
        return 0.5 * self.formation.distance

    def _held_direction(self, hold: bool, heading: float | None) -> FloatArray | None:
        """t̂ for a stopped leader (G23): its reported heading while the course is
        held, when it reports one (as ArduPilot's FOLLOW rotates its offset by the
        lead's heading); else the last course."""
        if hold and heading is not None:
            return np.array([math.cos(heading), math.sin(heading), 0.0])
        return self._last_dir

    def _hold_direction(self, velocity: FloatArray, dt: float) -> bool:
        """(G23) Stopped-leader hysteresis: True while the last course is held.

        The leader counts as stopped once its estimated speed falls below v_lo,
        or below v_hi (``restart_speed``) while moving against the last course
        (a reversal in one report); it counts as moving again above v_hi, or
        after it has kept above v_lo for :data:`CREEP_RELEASE` seconds (a leader
        that sets off slowly). With v_hi = v_lo (paper) never True.
        """
        last = self._last_dir
        if self.restart_speed <= self.stopped_speed or last is None:
            return False
        vx, vy, vz = velocity.tolist()
        if self.planar:
            vz = 0.0
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        lx, ly, lz = last.tolist()
        backwards = vx * lx + vy * ly + vz * lz < 0.0
        if self._leader_stopped:
            self._creep = self._creep + dt if speed >= self.stopped_speed else 0.0
            self._leader_stopped = speed < self.restart_speed and self._creep < CREEP_RELEASE
        else:
            self._creep = 0.0
            limit = self.restart_speed if backwards else self.stopped_speed
            self._leader_stopped = speed < limit
        return self._leader_stopped

    def _update_integral(
        self, integ: IntegralAction, g: Guidance, dt: float, status: FollowerStatus
    ) -> None:
        """ċ = l_⊥/(n K_⊥) + l_∥/(n K_∥) along unit(v_E), gated and bounded (G16).

        Integrates only near E (|l| ≤ gate·Δ_E, floor 2 ε_f), not during the
        first K_⊥ after a reference change (or the start), and, outside the
        tolerance band ε_f, only while the error is quasi-steady: while |l|
        shrinks or grows faster than |l|/(2 K_⊥) (a transient after a
        manoeuvre) the integrator holds, so transients do not wind it up.
        Inside the band it always runs (there the rate test measures only the
        noise of the leader reports).
        """
        if dt <= 0.0 or status is not FollowerStatus.TRACKING:
            self._prev_l = None
            return  # frozen while predicting: no fresh data to integrate against
        lx, ly, lz = g.error.tolist()
        l_norm = math.sqrt(lx * lx + ly * ly + lz * lz)
        prev, self._prev_l = self._prev_l, l_norm
        gains = self.gains
        delta_e = gains.k0 + gains.kl
        vx, vy, vz = g.slot_velocity.tolist()
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed < self.stopped_speed or delta_e <= 0.0:
            return
        k_loop = delta_e / speed  # K_⊥ (A1)
        if prev is not None:  # closing rate of |l|, low-passed over K_⊥/4
            alpha = dt / (0.25 * k_loop + dt)
            self._closing += alpha * ((prev - l_norm) / dt - self._closing)
        if self._hold == math.inf:  # a new reference (or start): hold for K_⊥ first
            self._hold = k_loop
        self._hold -= dt
        if self._hold > 0.0:
            return
        eps_f = formation_tolerance(self.formation) if self.tolerance is None else self.tolerance
        if l_norm > max(integ.gate * delta_e, 2.0 * eps_f) or (
            l_norm > eps_f and abs(self._closing) > 0.5 * l_norm / k_loop
        ):
            return
        px, py, pz = vx / speed, vy / speed, vz / speed
        l_par = lx * px + ly * py + lz * pz
        qx, qy, qz = lx - l_par * px, ly - l_par * py, lz - l_par * pz
        k_perp = integ.time_factor * k_loop
        cx, cy, cz = self._c
        cx, cy, cz = cx + dt * qx / k_perp, cy + dt * qy / k_perp, cz + dt * qz / k_perp
        u = float(g.speed)
        if (
            integ.along_track
            and gains.kp > 0.0
            and self.limits.u_min < u < self.limits.u_max  # conditional integration
        ):
            k_par = integ.time_factor * gains.ks / (gains.kp * self.limits.u_max)
            step = dt * l_par / k_par
            cx, cy, cz = cx + step * px, cy + step * py, cz + step * pz
        # Anti-windup: bound each part of c (re-projected on the current path direction).
        c_par = cx * px + cy * py + cz * pz
        bx, by, bz = cx - c_par * px, cy - c_par * py, cz - c_par * pz
        b_norm = math.sqrt(bx * bx + by * by + bz * bz)
        lim_perp = integ.limit * delta_e
        if b_norm > lim_perp:
            s = lim_perp / b_norm
            bx, by, bz = bx * s, by * s, bz * s
        lim_par = integ.limit * gains.ks if integ.along_track else 0.0
        c_par = min(max(c_par, -lim_par), lim_par)
        if self.planar:
            bz = 0.0
        self._c = [bx + c_par * px, by + c_par * py, bz + c_par * pz]

    def _update_crab(self, own: VehicleState, dt: float) -> None:
        """(G25) β ← β + min(1, dt/τ_β)·(wrap(χ − ψ) − β), held while the speed over
        ground is below v_β, the heading turns faster than r_β or |wrap(χ − ψ)| > β_max."""
        vn, ve, _ = own.velocity.tolist()
        if vn * vn + ve * ve < CRAB_MIN_SPEED * CRAB_MIN_SPEED:
            return
        if abs(own.yaw_rate) > CRAB_TURN_RATE:
            return
        b = wrap_pi(math.atan2(ve, vn) - own.heading)
        if abs(b) > CRAB_MAX:
            return
        self._beta += min(1.0, dt / CRAB_TIME_CONSTANT) * (b - self._beta)

    def _update_d_dot(self, d_vec: FloatArray, dt: float) -> None:
        """First-order filtered d𝐃/dt (step 6, feedforward="equilibrium")."""
        if self.feedforward is not Feedforward.EQUILIBRIUM:
            return
        if self._prev_d is None:
            self._prev_d, self._d_span = d_vec, 0.0
            return
        span = self._d_span + dt  # since _prev_d (dt itself, unless calls came too close)
        if span < RATE_MIN_DT:  # a rounding error apart: difference over a longer interval
            self._d_span = span
            return
        raw = (d_vec - self._prev_d) / span
        alpha = span / (self.feedforward_time_constant + span)
        self._d_dot = self._d_dot + alpha * (raw - self._d_dot)
        self._prev_d, self._d_span = d_vec, 0.0

    def _failsafe_velocity(self) -> FloatArray:
        if self.failsafe is Failsafe.HOLD:
            return self._last_nu
        if self.failsafe is Failsafe.CONTINUE and self._last_leader_velocity is not None:
            v = self._last_leader_velocity.copy()
            if self.planar:
                v[2] = 0.0
            return v
        return np.zeros(3)

    def _safe(
        self,
        t: float,
        own: VehicleState,
        nu: FloatArray,
        est: LeaderEstimate | None,
        neighbours: list[tuple[float, float, float]],
    ) -> tuple[FloatArray, SafetyAction]:
        """The safety filter on ν (docs/safety.md); ν unchanged without a safety layer."""
        if self.safety is None:
            return nu, SafetyAction.NONE
        if not _finite3(nu):
            return nu, SafetyAction.NONE  # _emit replaces it and counts it
        lp = None if est is None else est.position
        lv = None if est is None else est.velocity
        return self.safety.apply(t, own, nu, lp, lv, neighbours)

    def _emit(
        self,
        t: float,
        nu: FloatArray,
        status: FollowerStatus,
        g: Guidance | None,
        *,
        acceleration: FloatArray | None = None,
        safety: SafetyAction = SafetyAction.NONE,
    ) -> Command:
        if not _finite3(nu):  # cannot happen for finite inputs; never pass it on
            self.non_finite_commands += 1
            nu = np.zeros(3)
        norm = math.hypot(*nu.tolist())  # not sqrt(ν·ν): no overflow for a huge ν
        if norm > self.limits.u_max:
            nu = nu * (self.limits.u_max / norm)
        if acceleration is not None and not _finite3(acceleration):
            acceleration = None
        sent = nu
        if self._beta != 0.0:  # (G25): the heading that makes good the course of ν
            sent = _rotate_horizontal(nu, -self._beta)
            if acceleration is not None:
                acceleration = _rotate_horizontal(acceleration, -self._beta)
        cmd = Command.from_velocity(
            t,
            sent,
            status=status,
            guidance=g,
            fallback_course=self._last_course,
            acceleration=acceleration,
            safety=safety,
        )
        self._last_nu = nu.copy()  # ν over ground: a held ν is compensated again when sent
        self._last_course = cmd.course
        return cmd


def _flag(name: str, value: object, default: bool) -> bool:
    """A Follower on/off keyword: None means ``default`` (the profile's)."""
    if value is None:
        return default
    if not isinstance(value, bool):
        raise TypeError(f"Follower: {name} must be a bool or None, got {value!r}")
    return value


def _off_track(own_position: FloatArray, leader_position: FloatArray, course: FloatArray) -> float:
    """How far the follower is off the line through the leader along ``course``
    (a horizontal direction, any length) [m]; 0 for a zero course."""
    tx, ty = float(course[0]), float(course[1])
    n = math.hypot(tx, ty)
    if not n > 0.0:
        return 0.0
    dx = float(own_position[0]) - float(leader_position[0])
    dy = float(own_position[1]) - float(leader_position[1])
    return abs(-dx * ty + dy * tx) / n


def _without_astern(nu: FloatArray, course: FloatArray) -> FloatArray:
    """(G26) ν less its horizontal component against ``course`` (a horizontal
    direction, any length); ν unchanged when that component is ahead."""
    tx, ty = float(course[0]), float(course[1])
    n = math.hypot(tx, ty)
    if not n > 0.0:
        return nu
    tx, ty = tx / n, ty / n
    vx, vy, vz = nu.tolist()
    along = vx * tx + vy * ty
    if along >= 0.0:
        return nu
    return np.array([vx - along * tx, vy - along * ty, vz])


def _rotate_horizontal(v: FloatArray, angle: float) -> FloatArray:
    """v turned by ``angle`` [rad] about NED down (positive: clockwise from above)."""
    x, y, z = v.tolist()
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * x - s * y, s * x + c * y, z])


def _vec(v: FloatArray) -> tuple[float, float, float]:
    x, y, z = v.tolist()
    return x, y, z


def _vec3(c: list[float]) -> tuple[float, float, float]:
    return c[0], c[1], c[2]


def _moving(v: FloatArray) -> bool:
    """v·v > 0 (as the array product would say, a few µs sooner)."""
    x, y, z = v.tolist()
    return bool(x * x + y * y + z * z > 0.0)


def _finite3(v: FloatArray) -> bool:
    """All three entries finite (a few µs cheaper than np.all(np.isfinite(v)))."""
    x, y, z = v.tolist()
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(z)


def _as_list(leader: LeaderInput) -> Sequence[LeaderMeasurement]:
    if leader is None:
        return ()
    if isinstance(leader, LeaderMeasurement):
        return (leader,)
    items = list(leader)
    for i, m in enumerate(items):
        if not isinstance(m, LeaderMeasurement):
            raise TypeError(f"Follower.update: leader[{i}] must be a LeaderMeasurement, got {m!r}")
    return items
