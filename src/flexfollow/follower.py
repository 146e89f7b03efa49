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
   step 6, first-order filtered finite difference of 𝐃),
5. while lost, applies the declared failsafe,
6. checks the command is finite and within u_max before it leaves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from flexfollow import _checks
from flexfollow.controller import LeaderInput
from flexfollow.estimation import EstimatorConfig, LeaderEstimate, LeaderEstimator
from flexfollow.guidance import DEFAULT_STOPPED_SPEED, DirectionSource, Guidance, guidance
from flexfollow.parameters import (
    Feedforward,
    Formation,
    FrameKind,
    Gains,
    Limits,
    Profile,
    Repulsion,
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

FloatArray = _checks.FloatArray


class Follower:
    """The paper's follower as a controller: ``update(t, own, leader) -> Command``.

    Args:
        formation, gains, limits: the law's parameters (changeable at run
            time with :meth:`set_formation`, :meth:`set_gains`).
        planar: surface vehicle (z ignored).
        frame: ``"course"`` or ``"velocity"`` leader frame.
        repulsion: collision-avoidance field (paper eq. 14), or None.
        feedforward: ``"leader"`` (v_E = v_l, the paper) or ``"equilibrium"``.
        feedforward_time_constant: τ_f [s] of the first-order filter on d𝐃/dt.
        timeout: [s] without leader data after which the leader is lost
            (3 s, as ArduPilot FOLL_TIMEOUT and PX4 Follow-Target use).
        stale_after: [s] after which the status is ``predicting``.
        failsafe: ``"stop"``, ``"hold"`` or ``"continue"`` while lost.
        estimator: tuning of the leader filter (its restart gap defaults to
            ``timeout``).
        stopped_speed: v_lo [m/s].
        tolerance: ε_f [m] of the formation phase.
        profile: ``"paper"`` (the paper's law, bit for bit) or ``"slot"``
            (the default profile, docs/guidance-law.md).
        safety: the safety layer (keep-out filter and go-around,
            docs/safety.md), or None for none.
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
        feedforward: Feedforward | str = Feedforward.LEADER,
        feedforward_time_constant: float = 1.0,
        timeout: float = 3.0,
        stale_after: float = 1.0,
        failsafe: Failsafe | str = Failsafe.STOP,
        estimator: EstimatorConfig | None = None,
        stopped_speed: float = DEFAULT_STOPPED_SPEED,
        tolerance: float | None = None,
        profile: Profile | str = Profile.PAPER,
        safety: SafetyConfig | None = None,
    ) -> None:
        self.profile = _checks.choice("Follower.profile", profile, Profile)
        self.set_formation(formation)
        self.set_gains(gains)
        if not isinstance(limits, Limits):
            raise TypeError(f"Follower: limits must be a Limits, got {type(limits).__name__}")
        if repulsion is not None and not isinstance(repulsion, Repulsion):
            raise TypeError(f"Follower: repulsion must be a Repulsion, got {repulsion!r}")
        self.limits = limits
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
        self.tolerance = (
            None if tolerance is None else _checks.at_least("Follower.tolerance", tolerance, 0.0)
        )
        if estimator is None:
            estimator = EstimatorConfig(restart_gap=self.timeout)
        self.estimator = LeaderEstimator(estimator)
        if safety is not None and not isinstance(safety, SafetyConfig):
            raise TypeError(f"Follower: safety must be a SafetyConfig, got {safety!r}")
        self.safety = None if safety is None else SafetyLayer(safety, limits, planar=self.planar)
        """The safety layer (its counters: ``filtered``, ``go_around``, ``infeasible``)."""
        self.non_finite_commands = 0
        """How often the final check replaced a non-finite command (should stay 0)."""
        self.reset()

    # -- run-time changes ---------------------------------------------------
    def set_formation(self, formation: Formation) -> None:
        """Change D, Ψ, Φ; the d𝐃/dt estimate is not differentiated across the jump."""
        if not isinstance(formation, Formation):
            raise TypeError(f"formation must be a Formation, got {type(formation).__name__}")
        self.formation = formation
        self._prev_d: FloatArray | None = None

    def set_gains(self, gains: Gains) -> None:
        if not isinstance(gains, Gains):
            raise TypeError(f"gains must be a Gains, got {type(gains).__name__}")
        self.gains = gains

    def reset(self) -> None:
        """Forget the leader and all memory (counters are kept)."""
        self.estimator.reset()
        self._last_t: float | None = None
        self._last_dir: FloatArray | None = None
        self._last_fwd: FloatArray | None = None
        self._prev_d = None
        self._d_dot = np.zeros(3)
        self._last_nu = np.zeros(3)
        self._last_course = 0.0
        self._last_leader_velocity: FloatArray | None = None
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
        """
        t = _checks.finite("Follower.update: t", t)
        if not isinstance(own, VehicleState):
            raise TypeError(f"Follower.update: own must be a VehicleState, got {own!r}")
        if self._last_t is not None and t < self._last_t:
            raise ValueError(
                f"Follower.update: t must not decrease, got t={t!r} after t={self._last_t!r}"
            )
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        for m in _as_list(leader):
            self.estimator.add(m)

        est = self.estimator.predict(t)
        if est is not None and (
            est.age < -self.timeout or not (_finite3(est.position) and _finite3(est.velocity))
        ):
            # A report stamped further ahead of our clock than the timeout is corrupt:
            # it would make every genuine report "out of order" until the clock caught up.
            # An estimate that overflowed is no estimate either. Forget it: lost.
            self.estimator.reset()
            est = None
        if est is None or est.age > self.timeout:
            self._prev_d = None
            nu, action = self._safe(t, own, self._failsafe_velocity(), None, neighbours)
            return self._emit(t, nu, FollowerStatus.LOST, None, action)
        status = (
            FollowerStatus.PREDICTING if est.age > self.stale_after else FollowerStatus.TRACKING
        )
        self._last_leader_velocity = est.velocity

        v_e = None
        if self.feedforward is Feedforward.EQUILIBRIUM:
            v_e = est.velocity + self._d_dot
        formation = self.formation
        if self.safety is not None:  # go-around: the slot travels around the leader
            formation = self.safety.shape(t, own.position, est.position, est.velocity, formation)
        g = guidance(
            own.position,
            est.position,
            est.velocity,
            formation,
            self.gains,
            self.limits,
            planar=self.planar,
            frame=self.frame,
            repulsion=self.repulsion,
            leader_heading=est.heading,
            neighbours=neighbours,
            last_direction=self._last_dir,
            last_forward=self._last_fwd,
            equilibrium_velocity=v_e,
            stopped_speed=self.stopped_speed,
            tolerance=self.tolerance,
        )
        if g.direction_source is DirectionSource.VELOCITY:
            self._last_dir = g.leader_direction
        self._last_fwd = g.forward
        self._update_d_dot(g.formation_vector, dt)
        nu, action = self._safe(t, own, g.velocity, est, neighbours)
        return self._emit(t, nu, status, g, action)

    # -- internals ----------------------------------------------------------
    def _update_d_dot(self, d_vec: FloatArray, dt: float) -> None:
        """First-order filtered d𝐃/dt (step 6, feedforward="equilibrium")."""
        if self.feedforward is not Feedforward.EQUILIBRIUM:
            return
        if self._prev_d is not None and dt > 0.0:
            raw = (d_vec - self._prev_d) / dt
            alpha = dt / (self.feedforward_time_constant + dt)
            self._d_dot = self._d_dot + alpha * (raw - self._d_dot)
        self._prev_d = d_vec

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
        neighbours: ArrayLike | Sequence[ArrayLike],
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
        safety: SafetyAction = SafetyAction.NONE,
    ) -> Command:
        if not _finite3(nu):  # cannot happen for finite inputs; never pass it on
            self.non_finite_commands += 1
            nu = np.zeros(3)
        norm = math.hypot(*nu.tolist())  # not sqrt(ν·ν): no overflow for a huge ν
        if norm > self.limits.u_max:
            nu = nu * (self.limits.u_max / norm)
        cmd = Command.from_velocity(
            t, nu, status=status, guidance=g, fallback_course=self._last_course, safety=safety
        )
        self._last_nu = cmd.velocity
        self._last_course = cmd.course
        return cmd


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
