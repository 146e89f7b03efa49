"""Link faults on the wire: loss, latency with jitter, reordering and outages.

:class:`FaultyLink` stands where a pymavlink connection would: messages
encoded through its ``mav`` are held back as bytes and written to the real
connection when due (:meth:`FaultyLink.pump`), or dropped. Time is whatever
clock the caller passes (the publisher's leader time), so runs are
reproducible from ``seed``. ``flexfollow publish-leader --loss … --latency …
--reorder … --outage START:DURATION`` puts it on a published leader.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flexfollow.runtime.mav import MAV


@dataclass(frozen=True)
class LinkFaults:
    """What the wire does to each message.

    Attributes:
        loss: probability [0, 1) that a message is dropped.
        latency_s: fixed transport delay [s].
        jitter_s: extra delay, uniform in [0, jitter_s] [s].
        reorder: probability that a message is held back ``reorder_delay_s``
            more (so later messages overtake it).
        reorder_delay_s: [s].
        outages: (start [s], duration [s]) windows in which every message is lost.
        seed: of the random draws.
    """

    loss: float = 0.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    reorder: float = 0.0
    reorder_delay_s: float = 0.3
    outages: tuple[tuple[float, float], ...] = field(default_factory=tuple)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("loss", "reorder"):
            p = getattr(self, name)
            if not (math.isfinite(p) and 0.0 <= p < 1.0):
                raise ValueError(f"LinkFaults.{name} must lie in [0, 1), got {p!r}")
        for name in ("latency_s", "jitter_s", "reorder_delay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"LinkFaults.{name} must be ≥ 0, got {v!r}")
        for i, (start, duration) in enumerate(self.outages):
            if not (math.isfinite(start) and math.isfinite(duration) and duration > 0.0):
                raise ValueError(
                    f"LinkFaults.outages[{i}] must be (start, duration > 0), got "
                    f"{(start, duration)!r}"
                )

    def in_outage(self, t: float) -> bool:
        return any(start <= t < start + duration for start, duration in self.outages)


@dataclass
class FaultCounters:
    sent: int = 0
    dropped: int = 0
    delivered: int = 0
    reordered: int = 0


class FaultyLink:
    """A connection-like object whose messages cross a faulty wire to ``conn``."""

    def __init__(
        self, conn: Any, faults: LinkFaults, *, source_system: int, source_component: int = 1
    ) -> None:
        self.conn = conn
        self.faults = faults
        self.rng = np.random.default_rng(faults.seed)
        self.mav = MAV.MAVLink(self, srcSystem=source_system, srcComponent=source_component)
        self.counters = FaultCounters()
        self._queue: list[tuple[float, int, bytes]] = []
        self._seq = 0
        self._now = 0.0

    def pump(self, t: float) -> None:
        """Set the time to ``t`` and deliver every message due by then."""
        self._now = t
        while self._queue and self._queue[0][0] <= t:
            _, _, buf = heapq.heappop(self._queue)
            self.conn.write(buf)
            self.counters.delivered += 1

    def write(self, buf: bytes) -> None:
        f = self.faults
        self.counters.sent += 1
        t = self._now
        if f.in_outage(t) or (f.loss > 0.0 and self.rng.random() < f.loss):
            self.counters.dropped += 1
            return
        delay = f.latency_s + (f.jitter_s * float(self.rng.random()) if f.jitter_s else 0.0)
        if f.reorder > 0.0 and self.rng.random() < f.reorder:
            delay += f.reorder_delay_s
            self.counters.reordered += 1
        self._seq += 1
        heapq.heappush(self._queue, (t + delay, self._seq, bytes(buf)))
        if delay == 0.0:
            self.pump(t)

    def recv_msg(self) -> None:
        return None

    def close(self) -> None:
        self.conn.close()
