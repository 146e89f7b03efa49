"""Seeded mutations of the shipped scenarios: validation refuses cleanly or the run works.

2400 mutations (300 per shipped file; seeded, so a failure reproduces by its
id): a value replaced by a hostile one (0, −1, 1e308, 5e-324, 1e20, NaN,
a string, an empty array, …) or scaled by 1e-6 … 1e6 through ``--set``, a
line deleted, duplicated or cut short in the text. Each one must, within a
time limit (a hang detector, not a speed test):

* load (validation passed), or
* raise :class:`ScenarioError` whose text starts with the file's name and
  whose every problem names a key path, or a line for a TOML syntax error;

never another exception. A seeded sample of the mutations that validate is
then run for a few seconds: validation must mean the run does not crash; the
first :data:`OUTPUT_SAMPLE` of them go through the whole command's output stage
(CSV, metrics, figures, MCAP), where a value the simulation survives can still
break a writer (a start instant the logs cannot stamp, a distance matplotlib
overflows on).
"""

from __future__ import annotations

import random
import signal
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flexfollow.cli import shipped_scenarios
from flexfollow.scenario import ScenarioError, build_world, loads

PER_FILE = 300
TIME_LIMIT_S = 10
"""Per mutation: far above a validation (~10 ms), far below a hang."""
RUN_SAMPLE = 12
RUN_DURATION_S = 4.0
OUTPUT_SAMPLE = 4

HOSTILE = [
    "0", "-1", "0.0", "-0.0", "1", "2", "0.5", "3.7", "-3.7", "1e-9", "5e-324", "1e300",
    "1e308", "-1e308", "1e20", "99999999999999999999", "-99999999999999999999", "1e6",
    "1e5", "-1e5", "360.5", "-720", "nan", "inf", "-inf", '"text"', '""', '"none"', "true",
    "false", "[]", "{}", "[0.0, 0.0]", "[1e308, 0.0, 0.0]", "[1.0, 2.0, 3.0, 4.0]", "[[0.0, 0.0]]",
    '["a", "b"]', '{ kind = "circle" }', '"route"', '"lawnmower"', '"moos_trail"', '"px4"',
    '"slot"', '"paper"', '"bounded"', '"2038-01-19T03:00:00Z"', '"1969-12-31T23:59:59Z"',
    '"2024-05-01T12:00:00+02:00"',
]  # fmt: skip
SCALES = [1e-6, 1e-3, 0.1, 0.5, 2.0, 10.0, 1e3, 1e6, -1.0]


def _leaves(node: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    """Every (key path, value) of a parsed file; array-of-table entries by name or index."""
    if isinstance(node, dict):
        if path:
            yield path, node
        for key, value in node.items():
            yield from _leaves(value, (*path, key))
    elif isinstance(node, list) and node and all(isinstance(e, dict) for e in node):
        for i, e in enumerate(node):
            label = e.get("name") if isinstance(e.get("name"), str) else str(i)
            yield from _leaves(e, (*path, label))
    else:
        yield path, node


def _key(path: tuple[str, ...]) -> str:
    return ".".join(f'"{p}"' if "." in p else p for p in path)


def _mutations(name: str, text: str, n: int) -> list[tuple[str, str, list[str]]]:
    """(id, text, overrides) for ``n`` seeded mutations of one file."""
    rng = random.Random(f"mutations:{name}")
    raw = tomllib.loads(text)
    leaves = [(p, v) for p, v in _leaves(raw) if "." not in "".join(p)]
    lines = text.splitlines(keepends=True)
    out = []
    for i in range(n):
        roll = rng.random()
        if roll < 0.6:
            path, _ = rng.choice(leaves)
            value = rng.choice(HOSTILE)
            out.append((f"{name}#{i} set {_key(path)}={value}", text, [f"{_key(path)}={value}"]))
        elif roll < 0.8:
            numbers = [(p, v) for p, v in leaves if isinstance(v, (int, float))]
            path, v = rng.choice(numbers)
            scaled = v * rng.choice(SCALES)
            value = (
                repr(int(scaled))
                if isinstance(v, int) and not isinstance(v, bool)
                else repr(float(scaled))
            )
            out.append((f"{name}#{i} scale {_key(path)}={value}", text, [f"{_key(path)}={value}"]))
        else:
            k = rng.randrange(len(lines))
            kind = rng.choice(["delete", "duplicate", "truncate"])
            if kind == "delete":
                new = lines[:k] + lines[k + 1 :]
            elif kind == "duplicate":
                new = lines[: k + 1] + lines[k:]
            else:
                line = lines[k]
                new = [*lines[:k], line[: rng.randrange(len(line) + 1)], "\n", *lines[k + 1 :]]
            out.append((f"{name}#{i} {kind} line {k + 1}", "".join(new), []))
    return out


@contextmanager
def _time_limit(seconds: int, what: str) -> Iterator[None]:
    def fail(signum: int, frame: Any) -> None:
        raise TimeoutError(f"{what}: no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, fail)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _check_refusal(exc: ScenarioError, source: str, what: str) -> None:
    text = str(exc)
    assert text.startswith(source), (what, text)
    for path, message in exc.problems:
        assert message, (what, text)
        if not path:  # the file as a whole: it must point at a line
            assert "line" in message, (what, text)


@pytest.mark.skipif(not hasattr(signal, "SIGALRM"), reason="needs SIGALRM for the time limit")
def test_mutations_validate_or_are_refused_by_name_and_valid_ones_run(tmp_path: Path) -> None:
    from flexfollow.cli import run_scenario

    accepted: list[tuple[str, str, list[str], Path]] = []
    total = 0
    for name, path in shipped_scenarios().items():
        text = path.read_text(encoding="utf-8")
        for what, mutated, overrides in _mutations(name, text, PER_FILE):
            total += 1
            with _time_limit(TIME_LIMIT_S, what):
                try:
                    loads(mutated, base_dir=path.parent, overrides=overrides, name=name)
                except ScenarioError as exc:
                    _check_refusal(exc, name, what)
                    continue
            accepted.append((what, mutated, overrides, path.parent))
    assert total >= 2000
    # Enough of both outcomes for the test to mean something.
    assert 200 < len(accepted) < total - 200, len(accepted)

    rng = np.random.default_rng(20240611)
    outputs = 0  # runs taken through the output stage
    for k in rng.choice(len(accepted), size=RUN_SAMPLE, replace=False):
        what, mutated, overrides, base = accepted[int(k)]
        try:
            short = loads(
                mutated,
                base_dir=base,
                overrides=[*overrides, f"scenario.duration_s={RUN_DURATION_S}"],
                name=what,
            )
        except ScenarioError as exc:  # e.g. the mutation set a longer step than 4 s
            _check_refusal(exc, what, what)
            continue
        if outputs < OUTPUT_SAMPLE:  # the whole command's outputs, every variant
            outputs += 1
            with _time_limit(120, what):
                written = run_scenario(short, tmp_path / f"out{outputs}")
            assert set(written["variants"]) == set(short.variant_names()), what
            assert (tmp_path / f"out{outputs}" / "metrics.json").is_file(), what
            continue
        for variant in short.variant_names():
            run = short.variant(variant)
            with _time_limit(60, what):
                result = build_world(run).run(run.scenario.duration_s)
            assert result.time[-1] == pytest.approx(RUN_DURATION_S, abs=run.scenario.step_s)
            for body in result.names:
                assert np.all(np.isfinite(result[body].position)), (what, variant, body)


def test_the_mutations_are_seeded() -> None:
    path = shipped_scenarios()["fig5_reference_changes.toml"]
    text = path.read_text(encoding="utf-8")
    a = _mutations("x", text, 50)
    assert a == _mutations("x", text, 50)
    assert len({w for w, _, _ in a}) == 50


def test_a_scenario_file_path_is_named(tmp_path: Path) -> None:
    # the refusal of a file names that file (as load gives it), not "<string>"
    from flexfollow.scenario import load

    p = tmp_path / "x.toml"
    src = shipped_scenarios()["fig5_reference_changes.toml"].read_text(encoding="utf-8")
    p.write_text(src.replace("step_s = 0.05", "step_s = 5.0"), encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load(p)
    assert str(info.value).startswith(str(p))
