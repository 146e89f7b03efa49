"""The leader timeout and the 'predicting' threshold are written once (flexfollow.defaults)."""

from __future__ import annotations

import inspect

from flexfollow import Follower, defaults
from flexfollow.baselines import common
from flexfollow.estimation import EstimatorConfig
from flexfollow.runtime.config import FailsafeSection
from flexfollow.safety import SafetyConfig
from flexfollow.scenario.schema import FollowConfig


def test_every_entry_point_takes_the_one_leader_timeout() -> None:
    follower = inspect.signature(Follower.__init__).parameters
    assert follower["timeout"].default == defaults.TIMEOUT
    assert follower["stale_after"].default == defaults.STALE_AFTER
    assert SafetyConfig(radius=1.0).leader_timeout == defaults.TIMEOUT
    runtime = FailsafeSection()
    assert (runtime.timeout_s, runtime.stale_after_s) == (defaults.TIMEOUT, defaults.STALE_AFTER)
    fields = FollowConfig.model_fields
    assert (fields["timeout_s"].default, fields["stale_after_s"].default) == (
        defaults.TIMEOUT,
        defaults.STALE_AFTER,
    )
    assert (common.DEFAULT_TIMEOUT, common.DEFAULT_STALE_AFTER) == (
        defaults.TIMEOUT,
        defaults.STALE_AFTER,
    )
    assert EstimatorConfig().restart_gap == defaults.TIMEOUT


def test_no_module_writes_the_figures_again() -> None:
    """A literal 3 s / 1 s default on a timeout or staleness name, anywhere in the
    package but flexfollow.defaults, would be a second copy that can drift."""
    import re
    from pathlib import Path

    import flexfollow

    pattern = re.compile(r"\b(\w*(?:timeout|stale)\w*)\s*(?::[^=\n]*)?=\s*(3|1)(?:\.0*)?\b")
    # a simulated autopilot's own set-point timeout (ArduPilot's GUID_TIMEOUT), not the leader's
    allowed = {("runtime/sim_vehicle.py", "setpoint_timeout")}
    root = Path(flexfollow.__file__).parent
    found = [
        (str(path.relative_to(root)), m.group(1))
        for path in sorted(root.rglob("*.py"))
        if path.name != "defaults.py"
        for m in pattern.finditer(path.read_text(encoding="utf-8"))
    ]
    assert [f for f in found if f not in allowed] == []
