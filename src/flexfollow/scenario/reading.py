"""Read a scenario file, apply overrides and variants, validate, dry-build.

* :func:`load` / :func:`loads` read TOML, apply ``key.path=value`` overrides
  (:mod:`flexfollow.scenario.overrides`), validate (every error at once,
  each naming the file, the key path and its line and column), and build
  the base and every variant once (:func:`~flexfollow.scenario.build_world`),
  so a file that loads is a file that runs.
* :meth:`Scenario.variant <flexfollow.scenario.schema.Scenario.variant>`
  applies one ``[[variants]]`` entry on top of the file, then the load's
  overrides again (the command line always wins).
"""

from __future__ import annotations

import copy
import re
import tomllib
from collections.abc import Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from flexfollow import _checks
from flexfollow.scenario.building import build_world, source_name
from flexfollow.scenario.errors import (
    Loc,
    ScenarioError,
    position_of,
    problems_of,
    toml_positions,
)
from flexfollow.scenario.fields import RESERVED_VARIANT
from flexfollow.scenario.overrides import Override, apply, parse_override
from flexfollow.scenario.schema import FLEXFOLLOW_ONLY, PROFILE_ENTRIES, Scenario
from flexfollow.scenario.typetree import did_you_mean

__all__ = ["load", "loads", "make_variant"]


def load(
    path: str | PathLike[str], overrides: Sequence[str] = (), seed: int | None = None
) -> Scenario:
    """Read, override, validate and check a scenario file.

    Args:
        path: the TOML file; relative paths inside it start from its directory.
        overrides: ``"key.path=value"`` strings; the value is read as a TOML
            value (``1.5``, ``true``, ``[1, 2]``, ``{kp = 0.5}``, ``"text"``)
            and, when that fails, taken as a plain string.
        seed: replaces ``scenario.seed`` (applied after ``overrides``).

    Raises:
        ScenarioError: listing every problem found (with the file and key path).
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ScenarioError(
            str(p), [("", f"cannot read the file: {exc.strerror or exc}")]
        ) from None
    try:
        text = _checks.utf8_text(data)
    except _checks.NotUtf8 as exc:
        raise ScenarioError(str(p), [("", str(exc))]) from None
    return _load_text(text, str(p), p.resolve(), p.parent.resolve(), overrides, seed)


def loads(
    text: str,
    *,
    base_dir: str | PathLike[str] | None = None,
    overrides: Sequence[str] = (),
    seed: int | None = None,
    name: str = "<string>",
) -> Scenario:
    """Like :func:`load` for TOML text; relative paths start from ``base_dir`` (default: cwd)."""
    base = Path.cwd() if base_dir is None else Path(base_dir).resolve()
    return _load_text(text, name, None, base, overrides, seed)


def _load_text(
    text: str,
    source_name: str,
    source: Path | None,
    base_dir: Path,
    overrides: Sequence[str],
    seed: int | None,
) -> Scenario:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source_name, [("", f"TOML syntax error: {exc}")]) from None
    positions = toml_positions(text)
    problems: list[tuple[str, str]] = []
    ovs: list[Override] = []
    if isinstance(overrides, str):
        overrides = (overrides,)
    for text_ov in overrides:
        ov = parse_override(text_ov, problems)
        if ov is not None:
            ovs.append(ov)
    if seed is not None:
        ovs.append(Override("--seed", "scenario.seed", seed))
    if problems:  # report the path errors of the well-formed overrides too
        scratch = copy.deepcopy(raw)
        for ov in ovs:
            apply(scratch, Scenario, ov, problems)
        raise ScenarioError(source_name, problems)
    sc = _make(raw, ovs, ovs, source_name, source, base_dir, RESERVED_VARIANT, None, positions)
    # Check that the base and every variant validate and build, reporting all at once.
    try:
        build_world(sc)
    except ScenarioError as exc:
        problems.extend(exc.problems)
    base = set(problems)
    from_variants: dict[str, str] = {}
    for name in [v.name for v in sc.variants]:
        try:
            build_world(make_variant(sc, name))
        except ScenarioError as exc:
            problems.extend(
                (f"variant {name!r}: {p}" if p else f"variant {name!r}", m)
                for p, m in exc.problems
                if (p, m) not in base  # the base's own problems, reported once
            )
            from_variants |= {f"variant {name!r}: {p}": by for p, by in exc.given_by.items()}
    if problems:
        given = _given_by([(p, loc_of_path(p, raw)) for p, _ in problems], raw, ovs)
        raise ScenarioError(
            source_name,
            problems,
            positions=_positions(problems, raw, positions, ovs),
            given_by=given | from_variants,
        )
    return sc


def _in_file(loc: Loc, raw: Any) -> bool:
    """The file itself has a value at ``loc``."""
    node = raw
    for step in loc:
        in_table = isinstance(node, dict) and step in node
        in_array = isinstance(node, list) and isinstance(step, int) and 0 <= step < len(node)
        if not (in_table or in_array):
            return False
        node = node[step]
    return True


def _set_by(loc: Loc, changed: Loc, raw: Any) -> bool:
    """The value at ``loc`` is the override's at ``changed``: inside it, or a table
    the override made (``--set ….gains.kp`` where the file has no ``gains``)."""
    if loc[: len(changed)] == changed:
        return True
    return changed[: len(loc)] == loc and not _in_file(loc, raw)


def _given_by(
    located: Sequence[tuple[str, Loc | None]], raw: Any, overrides: Sequence[Override]
) -> dict[str, str]:
    """Problem path → the label of the (last) override whose key holds it."""
    out: dict[str, str] = {}
    marks = [(loc, ov.label) for ov in overrides if (loc := override_loc(ov.path, raw)) is not None]
    for path, loc in located:
        if loc is None:
            continue
        for changed, label in marks:
            if _set_by(loc, changed, raw):
                out[path] = label
    return out


def _positions(
    problems: Sequence[tuple[str, str]],
    raw: Any,
    positions: Mapping[Loc, tuple[int, int]],
    overrides: Sequence[Override] = (),
) -> dict[str, tuple[int, int]]:
    """(line, column) per problem path that the file itself writes."""
    out: dict[str, tuple[int, int]] = {}
    changed = [loc for ov in overrides if (loc := override_loc(ov.path, raw)) is not None]
    for path, _ in problems:
        loc = loc_of_path(path, raw)
        if loc is not None and any(_set_by(loc, c, raw) for c in changed):
            continue
        pos = None if loc is None else position_of(loc, positions)
        if pos is not None:
            out[path] = pos
    return out


def _make(
    raw: dict[str, Any],
    overrides: Sequence[Override],
    kept: Sequence[Override],
    source_name: str,
    source: Path | None,
    base_dir: Path,
    variant: str,
    context: str | None,
    positions: Mapping[Loc, tuple[int, int]],
) -> Scenario:
    data = copy.deepcopy(raw)
    problems: list[tuple[str, str]] = []
    for ov in overrides:
        apply(data, Scenario, ov, problems)
    if problems:
        raise ScenarioError(source_name, problems, context=context)
    _drop_law_keys(data, raw, overrides)
    try:
        sc = Scenario.model_validate(data, context={"base_dir": base_dir})
    except ValidationError as exc:
        located = problems_of(exc, data, Scenario)
        changed = [loc for ov in overrides if (loc := override_loc(ov.path, raw)) is not None]
        where = {
            p: position_of(loc, positions)
            for p, _, loc in located
            if not any(_set_by(loc, c, raw) for c in changed)  # a value the file does not hold
        }
        raise ScenarioError(
            source_name,
            [(p, m) for p, m, _ in located],
            context=context,
            positions={p: pos for p, pos in where.items() if pos is not None},
            given_by=_given_by([(p, loc) for p, _, loc in located], raw, overrides),
        ) from None
    sc._source = source
    sc._positions = dict(positions)
    sc._variant_maker = make_variant
    sc._source_name = source_name
    sc._raw = raw
    sc._overrides = tuple(kept)  # the load's own overrides, re-applied by every variant
    sc._variant = variant
    return sc


def make_variant(scenario: Scenario, name: str) -> Scenario:
    """Implementation of :meth:`Scenario.variant`."""
    if name == RESERVED_VARIANT and scenario.variant_name == RESERVED_VARIANT:
        return scenario
    names = [v.name for v in scenario.variants]
    src = source_name(scenario)
    if name not in names and name != RESERVED_VARIANT:
        hint = did_you_mean(name, names)
        raise ScenarioError(
            src,
            [("", f"no variant named {name!r}{hint}; variants: {', '.join(names) or 'none'}")],
        )
    raw = scenario._raw
    if raw is None:
        raw = scenario.model_dump(mode="json", by_alias=True, exclude_unset=True)
    ovs: list[Override] = []
    if name != RESERVED_VARIANT:  # (the base, asked of another variant: no set)
        label = f"variants[{name}].set"
        var = scenario.variants[names.index(name)]
        ovs = [Override(f'{label}."{k}"', k, v, from_variant=True) for k, v in var.set_.items()]
    return _make(
        raw,
        [*ovs, *scenario._overrides],
        scenario._overrides,
        src,
        scenario._source,
        scenario.base_dir,
        name,
        None if name == RESERVED_VARIANT else f"variant {name!r}",
        scenario._positions,
    )


_SEGMENT = re.compile(r"([^.\[\]]+)|\[([^\]]*)\]")


def loc_of_path(path: str, raw: Any) -> Loc | None:
    """The data location of a readable key path (``vehicles[follower].follow.x``
    → ``("vehicles", 1, "follow", "x")``), entries found by name or index."""
    loc: list[str | int] = []
    node = raw
    for m in _SEGMENT.finditer(path):
        key, label = m.group(1), m.group(2)
        if key is not None:
            loc.append(key)
            node = node.get(key) if isinstance(node, dict) else None
            continue
        if not isinstance(node, list):
            return tuple(loc) or None
        index = next(
            (i for i, e in enumerate(node) if isinstance(e, dict) and e.get("name") == label),
            int(label) if label.isdigit() and int(label) < len(node) else None,
        )
        if index is None:
            return tuple(loc) or None
        loc.append(index)
        node = node[index]
    return tuple(loc) or None


def _drop_law_keys(data: Any, raw: Any, overrides: Sequence[Override]) -> None:
    """An override that switches a follower to a baseline (``--set
    vehicles.f.follow.controller=moos_trail``, or a variant's ``set``) wins over
    the file and over an earlier source: the keys that only the project's law
    reads, in the file or set by a variant's ``set`` when the switch is the
    command line's, are dropped for that run. Written in the file itself, or set
    by the switch's own source (the same command line, the same variant), they
    are errors, whatever their order. The last switch of a follower decides:
    back to a flexfollow profile, nothing is dropped."""
    last: dict[Loc, Override] = {}
    for ov in overrides:
        loc = override_loc(ov.path, raw)
        if loc is not None and loc[-2:] == ("follow", "controller"):
            last[loc] = ov
    for loc, ov in last.items():
        if ov.value in PROFILE_ENTRIES.values():
            continue
        follow: Any = data
        for step in loc[:-1]:
            if isinstance(follow, dict):
                follow = follow.get(step)
            elif isinstance(follow, list) and isinstance(step, int):
                follow = follow[step]
            else:
                follow = None
        if not isinstance(follow, dict):
            continue
        for key in FLEXFOLLOW_ONLY:
            here = (*loc[:-1], key)
            set_too = any(
                (c := override_loc(o.path, raw)) is not None
                and c[: len(here)] == here
                and (ov.from_variant or not o.from_variant)  # the switch's source or later
                for o in overrides
            )
            if key in follow and not set_too:
                del follow[key]


def override_loc(path: str, raw: Any) -> Loc | None:
    """The data location a ``--set`` key path addresses (entries by name or
    index), as far as the file has it."""
    loc: list[str | int] = []
    node = raw
    for seg in path.split("."):
        seg = seg.strip()
        if isinstance(node, list):
            index = next(
                (i for i, e in enumerate(node) if isinstance(e, dict) and e.get("name") == seg),
                int(seg) if seg.isdigit() and int(seg) < len(node) else None,
            )
            if index is None:
                break
            loc.append(index)
            node = node[index]
        else:
            loc.append(seg)
            node = node.get(seg) if isinstance(node, dict) else None
    return tuple(loc) or None
