"""Set-point timing of `flexfollow follow`: jitter at 20 Hz and CPU per update (docs/runtime.md).

The node runs in this process at node.rate_hz = 20 in real time against a
`flexfollow sim-vehicle` (Otter) and a `flexfollow publish-leader` (10 Hz),
both separate processes on loopback. Measured: the wall-clock interval
between consecutive set-points (median, 99th percentile, worst; the ideal is
50 ms) and the CPU time of one node step (reading the links, the follower
update, sending), without and with the MCAP recording.

    .venv/bin/python benchmarks/runtime_timing.py [--seconds 30]
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from flexfollow.runtime import config
from flexfollow.runtime.node import FollowNode

CONFIG = """
[vehicle]
url = "udpout:127.0.0.1:{vport}"
model = "otter"
allow_arm = true
allow_mode_change = true
[leader]
url = "udpin:127.0.0.1:{lport}"
[formation]
distance_m = 30.0
bearing_deg = 270.0
[limits]
max_speed_mps = 3.0
[node]
rate_hz = 20.0
status_interval_s = 1000.0
{record}
"""


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def measure(seconds: float, record: bool, work: Path) -> dict[str, float]:
    vport, lport = _port(), _port()
    rec = f'record = "{work / "timing.mcap"}"' if record else ""
    conf = config.loads(CONFIG.format(vport=vport, lport=lport, record=rec), base_dir=work)
    cli = [sys.executable, "-c", "from flexfollow.cli import main; main()"]
    procs = [
        subprocess.Popen([*cli, "sim-vehicle", "--url", f"udpin:127.0.0.1:{vport}",
                          "--start=-40,-30"], stderr=subprocess.DEVNULL),
        subprocess.Popen([*cli, "publish-leader", "--to", f"udpout:127.0.0.1:{lport}",
                          "--legs", "1.5@0:10000"], stderr=subprocess.DEVNULL),
    ]  # fmt: skip
    try:
        node = FollowNode(conf)
        warm_end = time.monotonic() + 60.0  # until the vehicle streams and the node commands
        while node.step() is None and time.monotonic() < warm_end:
            time.sleep(0.05)
        period = 1.0 / conf.node.rate_hz
        sends, cpu = [], []
        next_wall = time.monotonic()
        end = next_wall + seconds
        while time.monotonic() < end:
            c0 = time.thread_time()
            cmd = node.step()
            c1 = time.thread_time()
            if cmd is not None:
                sends.append(time.monotonic())
                cpu.append(c1 - c0)
            next_wall += period
            delay = next_wall - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_wall = time.monotonic()
        node.shutdown()
    finally:
        for p in procs:
            p.terminate()
            p.wait(timeout=10)
    gaps = np.diff(np.asarray(sends)) * 1e3
    steps = np.asarray(cpu) * 1e6
    return {
        "setpoints": float(len(sends)),
        "interval_median_ms": float(np.median(gaps)),
        "interval_p99_ms": float(np.percentile(gaps, 99)),
        "interval_max_ms": float(np.max(gaps)),
        "cpu_per_step_median_us": float(np.median(steps)),
        "cpu_per_step_p99_us": float(np.percentile(steps, 99)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for record in (False, True):
            r = measure(args.seconds, record, Path(tmp))
            label = "with MCAP recording" if record else "no recording"
            print(f"{label}: " + ", ".join(f"{k} {v:.1f}" for k, v in r.items()), flush=True)


if __name__ == "__main__":
    main()
