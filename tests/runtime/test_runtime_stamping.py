"""The node stamps leader reports on the sender's clock (runtime/node.py, _stamp_batch)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pymavlink")

from runtime_rig import make_config, make_rig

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
            node._batch.append((sent, pos, None, None))
            (m,) = node._stamp_batch(sent_node + float(d))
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
            node._batch.append((0.1 * k, pos, None, None))
            node._stamp_batch(0.1 * k + OFFSET + 0.01)
        # the node was not scheduled for 3 s: 30 reports wait and are read together
        sent = [10.0 + 0.1 * j for j in range(30)]
        for t in sent:
            node._batch.append((t, pos, None, None))
        got = node._stamp_batch(sent[-1] + OFFSET + 0.01)
        assert max(abs(m.stamp - (t + OFFSET)) for m, t in zip(got, sent, strict=True)) < 0.02
        # a sender that restarts: its clock jumps back by 50 s; the stamps follow it
        for k in range(130, 150):
            node._batch.append((0.1 * k - 50.0, pos, None, None))
            (m,) = node._stamp_batch(0.1 * k + OFFSET + 0.01)
        assert abs(m.stamp - (0.1 * 149 + OFFSET)) < 0.02
    finally:
        rig.close()
