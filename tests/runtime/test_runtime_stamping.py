"""The node stamps leader reports on the sender's clock (runtime/node.py, _stamp_batch)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from runtime_rig import make_config, make_rig

from flexfollow.runtime import mav
from flexfollow.runtime.node import OWN_AGE_MAX_S

OFFSET = 100.0  # node clock − sender clock [s]


def _stamping_errors(delays: np.ndarray, rate: float = 1.0, period: float = 0.1) -> np.ndarray:
    """stamp − (send time on the node's clock) for reports read ``delays`` late, the
    node clock running ``rate`` times as fast as the sender's."""
    rig = make_rig(make_config(), legs=None)
    node, pos = rig.node, np.zeros(3)
    try:
        out = []
        for k, d in enumerate(delays):
            sent = period * k
            sent_node = OFFSET + rate * sent
            node._batch.append((sent, sent_node + float(d), pos, None, None))
            (m,) = node._stamp_batch()
            assert m.stamp <= sent_node + float(d)  # never later than it was read
            out.append(m.stamp - sent_node)
        return np.array(out)
    finally:
        rig.close()


@pytest.mark.parametrize("rate", [1.0, 0.977, 1.023])
def test_a_report_that_waited_in_the_socket_is_stamped_when_it_was_sent(rate: float) -> None:
    """Reports read 0-90 ms late (a 10 Hz node step): stamped when read they were
    45 ms late on average; on the fitted sender clock a fraction of that, also when
    the clocks run 2.3 % apart (PX4 SIH against the wall clock)."""
    rng = np.random.default_rng(7)
    delays = rng.uniform(0.0, 0.09, 600)
    err = _stamping_errors(delays, rate)[100:]
    read_time_error = float(np.mean(delays[100:]))
    assert read_time_error > 0.04
    assert float(np.mean(np.abs(err))) < 0.4 * read_time_error
    assert float(np.max(np.abs(err))) < 0.05


def test_a_backlog_is_stamped_old_and_a_sender_restart_resynchronises() -> None:
    rig = make_rig(make_config(), legs=None)
    node, pos = rig.node, np.zeros(3)
    try:
        for k in range(100):  # 10 s of reports read 10 ms late
            node._batch.append((0.1 * k, 0.1 * k + OFFSET + 0.01, pos, None, None))
            node._stamp_batch()
        # the node was not scheduled for 3 s: 30 reports wait and are read together
        sent = [10.0 + 0.1 * j for j in range(30)]
        for t in sent:
            node._batch.append((t, sent[-1] + OFFSET + 0.01, pos, None, None))
        got = node._stamp_batch()
        assert max(abs(m.stamp - (t + OFFSET)) for m, t in zip(got, sent, strict=True)) < 0.02
        # a sender that restarts: its clock jumps back by 50 s; the stamps follow it
        for k in range(130, 150):
            node._batch.append((0.1 * k - 50.0, 0.1 * k + OFFSET + 0.01, pos, None, None))
            (m,) = node._stamp_batch()
        assert abs(m.stamp - (0.1 * 149 + OFFSET)) < 0.02
    finally:
        rig.close()


def test_between_steps_a_report_is_read_when_it_arrives() -> None:
    """With the streams and the loop at the same rate (10 Hz: the sender's phase
    locked to the node's) no envelope removes a wait in the socket: it is the
    same for every report. So the node reads each report as it arrives
    (FollowNode.wait_reading), not at its next step."""
    rig = make_rig(make_config())
    node = rig.node
    try:
        rig.run(3.0)  # own fixes and leader reports flowing
        node.step()  # nothing left to read
        publisher = rig.publisher
        assert publisher is not None
        sent_at: list[float] = []

        def send() -> None:
            sent_at.append(time.monotonic())
            publisher.publish(rig.sim.t + 0.1)

        start_wall, start = time.monotonic(), node.clock.now()
        sender = threading.Timer(0.03, send)
        sender.start()
        node.wait_reading(start_wall + 0.3)
        sender.join()
        reads = [entry[1] for entry in node._batch]
        assert len(reads) == 1 and len(sent_at) == 1
        # read within the scheduler's wake-up of its sending (node clock = wall
        # clock here, 1x), well before the wait's end
        assert (reads[0] - start) - (sent_at[0] - start_wall) < 0.05
        assert reads[0] - start < 0.3 - 0.1 or sent_at[0] - start_wall > 0.15
    finally:
        rig.close()


def test_the_own_fix_is_carried_forward_to_the_step() -> None:
    """The law gets the own vehicle at the step's time: the newest fix plus its
    velocity times its age, the age at most OWN_AGE_MAX_S (no jump back when
    fixes are missing)."""
    wall = [0.0]
    rig = make_rig(make_config(), armed=True, mode=mav.Mode.GUIDED, wall=lambda: wall[0])
    node = rig.node
    try:
        rig.run(20.0)  # the follower under way towards its slot
        own = node.own
        assert own.position is not None and own.velocity is not None and own.fix is not None
        fix, v = own.position.copy(), own.velocity.copy()
        assert float(np.hypot(v[0], v[1])) > 0.5
        t_fix = own.fix[3]
        for age, carried in ((0.0, 0.0), (0.08, 0.08), (0.3, 0.3), (0.9, OWN_AGE_MAX_S)):
            wall[0] += age - (node.clock.now() - t_fix)
            state = node.own_state()
            assert state is not None
            # by the velocity it reports (LOCAL_POSITION_NED's while fresh, else the fix's)
            np.testing.assert_allclose(state.position, fix + state.velocity * carried, atol=1e-9)
        # the step's law uses it: l = E − r_f with r_f the carried-forward position
        cmd = node.step()
        assert cmd is not None and cmd.guidance is not None
        used = np.asarray(cmd.guidance.equilibrium) - np.asarray(cmd.guidance.error)
        np.testing.assert_allclose(used[:2], state.position[:2], atol=1e-6)
        assert float(np.linalg.norm(used[:2] - fix[:2])) > 0.2  # not the raw fix
    finally:
        rig.close()
