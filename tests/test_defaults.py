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

    pattern = re.compile(r"\b(\w*(?:timeout|stale)\w*)\s*(?::[^=\n]*)?=\s*(3|1)(?:\.0*)?(?![\d.])")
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


def test_the_formation_tolerance_and_the_step_are_written_once() -> None:
    import re
    from pathlib import Path

    import flexfollow
    from flexfollow import Formation
    from flexfollow.guidance import formation_tolerance
    from flexfollow.runtime.sim_vehicle import SimVehicleConfig
    from flexfollow.scenario.schema import ScenarioSection
    from flexfollow.sim.integrate import run_vehicle
    from flexfollow.sim.world import World

    for d in (0.0, 10.0, 20.0, 30.0, 400.0):
        assert formation_tolerance(Formation(d, 90.0)) == defaults.formation_tolerance(d)
    assert defaults.formation_tolerance(10.0) == 1.0 and defaults.formation_tolerance(40.0) == 2.0
    assert inspect.signature(World.__init__).parameters["dt"].default == defaults.STEP
    assert inspect.signature(run_vehicle).parameters["dt"].default == defaults.STEP
    assert ScenarioSection.model_fields["step_s"].default == defaults.STEP
    assert SimVehicleConfig().dt == defaults.STEP
    root = Path(flexfollow.__file__).parent
    again = re.compile(
        r"max\(1\.0, 0\.05|fmax\(1\.0, 0\.05|\bdt: float = 0\.05\b|step_s.*= 0\.05\b"
    )
    found = [
        str(p.relative_to(root))
        for p in sorted(root.rglob("*.py"))
        if p.name != "defaults.py" and again.search(p.read_text(encoding="utf-8"))
    ]
    assert found == []
