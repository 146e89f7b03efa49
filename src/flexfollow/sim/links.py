"""The radio / acoustic link that carries the leader's state to a follower.

Per simulator step the world calls ``link.offer(t, true_leader_state)`` and
then ``link.receive(t)``. The link samples the leader at its own rate,
optionally adds GNSS position noise, drops, delays (and optionally
duplicates) each message, and hands out every message whose arrival time
has come, as a :class:`~flexfollow.state.LeaderMeasurement` stamped with its
*sampling* time (the leader's clock = the follower's clock: a shared GNSS
time base). With jitter larger than the sampling period messages can
arrive out of order; the link keeps that, the follower's estimator copes.
"""

from __future__ import annotations

import heapq
import math
from enum import StrEnum

import numpy as np

from flexfollow import _checks
from flexfollow.sim.disturbances import Draws, GnssNoise
from flexfollow.state import LeaderMeasurement, VehicleState

FloatArray = _checks.FloatArray

_TOL = 1e-9
"""Time tolerance [s] for 'at or after' comparisons on the simulator grid."""


class JitterKind(StrEnum):
    """Distribution of the random extra delay added to ``latency``."""

    UNIFORM = "uniform"
    """Extra delay ~ U[0, jitter]: ``jitter`` is the bound."""
    HALF_NORMAL = "half-normal"
    """Extra delay = |N(0, jitter²)|: ``jitter`` is the σ of the Gaussian
    (mean 0.80 σ); unbounded tail, like queueing delays."""


class LeaderLink:
    """Rate-limited, lossy, delayed leader-state link.

    Args:
        rate_hz: nominal sampling rate [Hz] > 0.
        latency: minimum delay [s] ≥ 0 from sampling to arrival (propagation
            and processing); every message has arrival − stamp ≥ latency.
        jitter: random extra delay [s] ≥ 0 on top of ``latency``, with the
            distribution ``jitter_kind`` (uniform bound by default).
        loss: probability in [0, 1] that a sampled message is dropped.
        include_velocity: send the leader's velocity (else position only).
        position_noise: GNSS error added to the sampled position (its
            ``sigma_horizontal`` is reported as ``position_std``), or None.
        seed: seed of the link's own generators (loss, jitter, duplicates and
            velocity noise each use an independent child stream of
            ``numpy.random.SeedSequence(seed)``, so e.g. changing ``loss``
            does not change the delays drawn). ``position_noise`` has its own seed.
        duplicate: probability in [0, 1] that a delivered message is also
            delivered a second time, with its own delay draw.
        jitter_kind: ``"uniform"`` or ``"half-normal"`` (:class:`JitterKind`).
        include_heading: send the leader's heading.
        velocity_noise_std: 1-σ white noise [m/s] on each velocity axis
            (reported as ``velocity_std``), 0 for exact velocity.
        start_time: time [s] of the first nominal sample.

    Sampling: nominal times are ``start_time + k / rate_hz``. A sample is
    taken at the first offered (simulator) time at or after each nominal
    time, so the mean rate is exact and each stamp lags its nominal time by
    less than one simulator step; nominal times missed entirely (simulator
    slower than the link) are skipped, one sample per offer at most.

    Delivery: ``receive(t)`` returns, in arrival order (ties in sampling
    order), every message with arrival ≤ t (+1e-9 s, for grid rounding).
    Call ``offer`` before ``receive`` in a step, so a zero-latency message
    arrives in the step it was sampled.

    Counters: ``sent`` (messages sampled), ``dropped`` (lost), ``duplicated``
    (extra copies made), ``delivered`` (copies handed out by ``receive``),
    ``pending`` (in flight).
    """

    def __init__(
        self,
        rate_hz: float,
        latency: float = 0.0,
        jitter: float = 0.0,
        loss: float = 0.0,
        include_velocity: bool = True,
        position_noise: GnssNoise | None = None,
        *,
        seed: int | np.random.SeedSequence,
        duplicate: float = 0.0,
        jitter_kind: JitterKind | str = JitterKind.UNIFORM,
        include_heading: bool = True,
        velocity_noise_std: float = 0.0,
        start_time: float = 0.0,
    ) -> None:
        self.rate_hz = _checks.at_least("LeaderLink.rate_hz", rate_hz, 0.0, strict=True)
        self.period = 1.0 / self.rate_hz
        self.latency = _checks.at_least("LeaderLink.latency", latency, 0.0)
        self.jitter = _checks.at_least("LeaderLink.jitter", jitter, 0.0)
        self.loss = _checks.between("LeaderLink.loss", loss, 0.0, 1.0)
        self.duplicate = _checks.between("LeaderLink.duplicate", duplicate, 0.0, 1.0)
        self._jitter_kind: JitterKind = _checks.choice(
            "LeaderLink.jitter_kind", jitter_kind, JitterKind
        )
        self.include_velocity = bool(include_velocity)
        self.include_heading = bool(include_heading)
        if position_noise is not None and not isinstance(position_noise, GnssNoise):
            raise TypeError(
                f"LeaderLink.position_noise must be a GnssNoise or None, got {position_noise!r}"
            )
        self.position_noise = position_noise
        self.velocity_noise_std = _checks.at_least(
            "LeaderLink.velocity_noise_std", velocity_noise_std, 0.0
        )
        self.start_time = _checks.finite("LeaderLink.start_time", start_time)
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        loss_ss, jitter_ss, dup_ss, vel_ss = ss.spawn(4)
        # each generator serves one distribution, drawn a block at a time (Draws)
        self._loss_draw = Draws(np.random.default_rng(loss_ss).random).one
        jitter_rng = np.random.default_rng(jitter_ss)
        uniform = self._jitter_kind is JitterKind.UNIFORM
        self._jitter_draw = Draws(jitter_rng.random if uniform else jitter_rng.standard_normal).one
        self._dup_draw = Draws(np.random.default_rng(dup_ss).random).one
        self._vel_normals = Draws(np.random.default_rng(vel_ss).standard_normal).three
        self._k = 0  # index of the next nominal sample
        self._t_last = -math.inf
        self._queue: list[tuple[float, int, LeaderMeasurement]] = []
        self._seq = 0
        self.sent = 0
        self.dropped = 0
        self.duplicated = 0
        self.delivered = 0

    @property
    def jitter_kind(self) -> JitterKind:
        """The jitter's distribution (fixed: its generator draws from it ahead)."""
        return self._jitter_kind

    @property
    def pending(self) -> int:
        """Messages in flight (sampled, not dropped, not yet received)."""
        return len(self._queue)

    def _delay(self) -> float:
        if self.jitter == 0.0:
            return self.latency
        if self._jitter_kind is JitterKind.UNIFORM:
            return self.latency + self.jitter * self._jitter_draw()
        return self.latency + self.jitter * abs(self._jitter_draw())

    def _measurement(self, t: float, state: VehicleState) -> LeaderMeasurement:
        noise = self.position_noise
        if noise is None:
            pos = state.position.copy()
            pos_std = None
        else:
            pos = noise.apply(t, state.position)
            pos_std = noise.sigma_horizontal if noise.sigma_horizontal > 0.0 else None
        vel: FloatArray | None = None
        vel_std = None
        if self.include_velocity:
            sigma = self.velocity_noise_std
            if sigma > 0.0:
                vx, vy, vz = state.velocity.tolist()
                a, b, c = self._vel_normals()
                vel = np.array((vx + sigma * a, vy + sigma * b, vz + sigma * c))
                vel_std = sigma
            else:
                vel = state.velocity.copy()
        heading = float(state.heading) if self.include_heading else None
        return LeaderMeasurement.unchecked(t, pos, vel, pos_std, vel_std, heading)

    def _push(self, arrival: float, msg: LeaderMeasurement) -> None:
        heapq.heappush(self._queue, (arrival, self._seq, msg))
        self._seq += 1

    def offer(self, t: float, state: VehicleState) -> None:
        """Show the link the leader's true state at simulator time ``t``.

        Takes a sample if a nominal sampling time has come (see the class
        docstring). Times must not decrease.
        """
        if not math.isfinite(t):
            raise ValueError(f"LeaderLink.offer t must be finite, got {t!r}")
        if t < self._t_last:
            raise ValueError(
                f"LeaderLink.offer t must not decrease, got {t!r} after {self._t_last!r}"
            )
        self._t_last = t
        if t + _TOL < self.start_time + self._k * self.period:
            return
        # Next nominal time strictly after t.
        self._k = math.floor((t + _TOL - self.start_time) * self.rate_hz) + 1
        msg = self._measurement(t, state)
        self.sent += 1
        if self._loss_draw() < self.loss:
            self.dropped += 1
            return
        self._push(t + self._delay(), msg)
        if self.duplicate > 0.0 and self._dup_draw() < self.duplicate:
            self.duplicated += 1
            self._push(t + self._delay(), msg)

    def receive_timed(self, t: float) -> list[tuple[float, LeaderMeasurement]]:
        """Like :meth:`receive`, with each message's arrival time [s]."""
        out: list[tuple[float, LeaderMeasurement]] = []
        q = self._queue
        limit = t + _TOL
        while q and q[0][0] <= limit:
            arrival, _, msg = heapq.heappop(q)
            out.append((arrival, msg))
        self.delivered += len(out)
        return out

    def receive(self, t: float) -> list[LeaderMeasurement]:
        """Every message that has arrived by ``t``, in arrival order."""
        return [msg for _, msg in self.receive_timed(t)]
