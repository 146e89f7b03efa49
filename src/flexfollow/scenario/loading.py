"""Read a scenario file, apply overrides and variants, and build runnable worlds.

* :func:`load` / :func:`loads` read TOML, apply ``key.path=value`` overrides,
  validate (every error at once, each naming the file and the key path), and
  check that the base and every variant build.
* :meth:`Scenario.variant <flexfollow.scenario.schema.Scenario.variant>`
  applies one ``[[variants]]`` entry on top of the file, then the load's
  overrides again (the command line always wins).
* :func:`build_world` turns a scenario into a fresh :class:`~flexfollow.sim.world.World`.

**Key paths.** Dot-separated keys from the top of the file; an array of
tables is entered by an entry's ``name`` or by its 0-based index
(``vehicles.follower.follow.gains.k0_m``, ``vehicles.1.heading_deg``,
``tows.0.length_m``). Missing optional tables are created on the way
(``vehicles.follower.follow.link.loss=0.1`` adds a link table, which then
still needs its required ``rate_hz``). A table value is merged key by key
(``gains = {kp = 0.5}`` changes only ``kp``), except that a behaviour table
with a different ``kind`` replaces the old one; any other value (number,
string, array) replaces what was there.

**Seeds.** Every random process draws from its own stream
``numpy.random.SeedSequence(seed, spawn_key=(h(label₁), h(label₂), …))``,
h = the first 4 bytes of SHA-256 of the label, for the labels
(``environment``, ``current``), (``environment``, ``wind``) and
(``vehicles``, name, purpose) with purpose ``navigation_noise``, ``link``,
``link_gnss`` or ``controller``. A stream depends only on the seed and its
labels: adding a vehicle or reordering the file changes no other vehicle's
noise, and the same file and seed give a bit-identical run.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import math
import tomllib
import types
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Annotated, Any, TypeAlias, TypeVar, Union, get_args, get_origin

import numpy as np
from pydantic import BaseModel, ValidationError

from flexfollow.controller import Controller
from flexfollow.estimation import EstimatorConfig
from flexfollow.follower import Follower
from flexfollow.parameters import Formation, Gains, Limits, Repulsion, RepulsionKind
from flexfollow.scenario.schema import (
    PROBLEMS_ERROR,
    RESERVED_VARIANT,
    CircleBehaviour,
    ConstantVelocityBehaviour,
    FollowConfig,
    LawnmowerBehaviour,
    LinkConfig,
    RouteBehaviour,
    Scenario,
    ScriptedBehaviour,
    TrackBehaviour,
    VehicleConfig,
)
from flexfollow.sim.disturbances import GnssNoise, OceanCurrent, Wind
from flexfollow.sim.leaders import (
    Circle,
    ConstantVelocity,
    Lawnmower,
    RecordedTrack,
    Scripted,
    ScriptEntry,
    Trajectory,
    WaypointRoute,
)
from flexfollow.sim.links import LeaderLink
from flexfollow.sim.world import Body, FormationChange, SimResult, Tow, World
from flexfollow.vehicles.auv import remus100
from flexfollow.vehicles.base import Vehicle
from flexfollow.vehicles.multirotor import multirotor
from flexfollow.vehicles.simple_marine import simple_marine
from flexfollow.vehicles.usv import cybership2, otter, telemetron

__all__ = [
    "CONTROLLERS",
    "MODELS",
    "ControllerBuilder",
    "ScenarioError",
    "VehicleFactory",
    "build_flexfollow",
    "build_world",
    "followers",
    "leader_events",
    "load",
    "loads",
    "run",
    "seed_stream",
]

# ==========================================================================
# Registries
# ==========================================================================

VehicleFactory: TypeAlias = Callable[[float], Vehicle]
"""``factory(command_delay_s) -> Vehicle``."""

ControllerBuilder: TypeAlias = Callable[[FollowConfig, Vehicle, np.random.SeedSequence], Controller]
"""``builder(follow_table, vehicle, seed_sequence) -> Controller``: a fresh
controller for one run. ``seed_sequence`` is the follower's own
``controller`` stream, for controllers that draw random numbers."""

MODELS: dict[str, VehicleFactory] = {
    "otter": otter,
    "cybership2": cybership2,
    "telemetron": telemetron,
    "remus100": remus100,
    "multirotor": multirotor,
    "simple_marine": simple_marine,
}
"""Vehicle models by the name a file gives in ``model``; add entries to extend."""


def build_flexfollow(
    follow: FollowConfig, vehicle: Vehicle, seed: np.random.SeedSequence
) -> Controller:
    """The paper's law (:class:`~flexfollow.follower.Follower`); it draws no random numbers."""
    del seed
    rep = follow.repulsion
    g = follow.gains
    est = follow.estimator
    return Follower(
        Formation(follow.distance_m, follow.bearing_deg, follow.elevation_deg),
        Gains(k0=g.k0_m, kl=g.kl_m, kp=g.kp, ks=g.ks_m),
        Limits(
            u_max=vehicle.max_speed if follow.u_max_mps is None else follow.u_max_mps,
            u_min=vehicle.min_speed if follow.u_min_mps is None else follow.u_min_mps,
        ),
        planar=vehicle.planar if follow.planar is None else follow.planar,
        frame=follow.frame,
        repulsion=None
        if rep is None
        else Repulsion(rep.strength, RepulsionKind(rep.kind), rep.radius_m),
        feedforward=follow.feedforward,
        feedforward_time_constant=follow.feedforward_time_constant_s,
        timeout=follow.timeout_s,
        stale_after=follow.stale_after_s,
        failsafe=follow.failsafe,
        tolerance=follow.tolerance_m,
        profile=getattr(follow, "profile", "paper"),  # the shipped paper scenarios: the paper's law
        estimator=EstimatorConfig(
            process_noise=est.process_noise_m2ps3,
            position_std=est.position_std_m,
            velocity_std=est.velocity_std_mps,
            gate_sigma=est.gate_sigma,
            max_acceleration=est.max_acceleration_mps2,
            restart_gap=follow.timeout_s,
        ),
    )


CONTROLLERS: dict[str, ControllerBuilder] = {"flexfollow": build_flexfollow}
"""Follower controllers by the name a file gives in ``follow.controller``; add entries
(e.g. baselines) to extend. Validation accepts exactly the names registered here."""


# ==========================================================================
# Errors
# ==========================================================================


class ScenarioError(ValueError):
    """Everything wrong with a scenario, each problem with its key path.

    Attributes:
        source: the file (or ``"<string>"``).
        problems: (key path, message) pairs; the path is ``""`` for the file
            as a whole (unreadable, TOML syntax).
        context: e.g. ``"variant 'hybrid'"`` when the problems belong to one variant.
    """

    def __init__(
        self, source: str, problems: Sequence[tuple[str, str]], *, context: str | None = None
    ) -> None:
        self.source = source
        self.problems = tuple(dict.fromkeys(problems))
        self.context = context
        super().__init__(self._text())

    def __reduce__(self) -> tuple[Any, ...]:  # picklable (e.g. across processes)
        return (_rebuild_error, (type(self), self.source, self.problems, self.context))

    def _text(self) -> str:
        head = self.source + (f" ({self.context})" if self.context else "")
        lines = [f"{p}: {m}" if p else m for p, m in self.problems]
        if len(lines) == 1:
            return f"{head}: {lines[0]}"
        return f"{head}: {len(lines)} errors:\n" + "\n".join(f"  {line}" for line in lines)


def _rebuild_error(
    cls: type[ScenarioError],
    source: str,
    problems: Sequence[tuple[str, str]],
    context: str | None,
) -> ScenarioError:
    return cls(source, problems, context=context)


# ==========================================================================
# Loading
# ==========================================================================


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
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(
            str(p), [("", f"cannot read the file: {exc.strerror or exc}")]
        ) from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(str(p), [("", f"not UTF-8 text: {exc}")]) from None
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
    problems: list[tuple[str, str]] = []
    ovs: list[_Override] = []
    if isinstance(overrides, str):
        overrides = (overrides,)
    for text_ov in overrides:
        ov = _parse_override(text_ov, problems)
        if ov is not None:
            ovs.append(ov)
    if seed is not None:
        ovs.append(_Override("--seed", "scenario.seed", seed))
    if problems:  # report the path errors of the well-formed overrides too
        scratch = copy.deepcopy(raw)
        for ov in ovs:
            _apply(scratch, ov, problems)
        raise ScenarioError(source_name, problems)
    sc = _make(raw, ovs, ovs, source_name, source, base_dir, RESERVED_VARIANT, None)
    # Check that the base and every variant validate and build, reporting all at once.
    try:
        build_world(sc)
    except ScenarioError as exc:
        problems.extend(exc.problems)
    base = set(problems)
    for name in [v.name for v in sc.variants]:
        try:
            build_world(make_variant(sc, name))
        except ScenarioError as exc:
            problems.extend(
                (f"variant {name!r}: {p}" if p else f"variant {name!r}", m)
                for p, m in exc.problems
                if (p, m) not in base  # the base's own problems, reported once
            )
    if problems:
        raise ScenarioError(source_name, problems)
    return sc


def _make(
    raw: dict[str, Any],
    overrides: Sequence[_Override],
    kept: Sequence[_Override],
    source_name: str,
    source: Path | None,
    base_dir: Path,
    variant: str,
    context: str | None,
) -> Scenario:
    data = copy.deepcopy(raw)
    problems: list[tuple[str, str]] = []
    for ov in overrides:
        _apply(data, ov, problems)
    if problems:
        raise ScenarioError(source_name, problems, context=context)
    try:
        sc = Scenario.model_validate(data, context={"base_dir": base_dir})
    except ValidationError as exc:
        raise ScenarioError(source_name, _problems_of(exc, data), context=context) from None
    sc._source = source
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
    src = _source_name(scenario)
    if name not in names and name != RESERVED_VARIANT:
        hint = _did_you_mean(name, names)
        raise ScenarioError(
            src,
            [("", f"no variant named {name!r}{hint}; variants: {', '.join(names) or 'none'}")],
        )
    raw = scenario._raw
    if raw is None:
        raw = scenario.model_dump(mode="json", by_alias=True, exclude_unset=True)
    ovs: list[_Override] = []
    if name != RESERVED_VARIANT:  # (the base, asked of another variant: no set)
        label = f"variants[{name}].set"
        var = scenario.variants[names.index(name)]
        ovs = [_Override(f'{label}."{k}"', k, v) for k, v in var.set_.items()]
    return _make(
        raw,
        [*ovs, *scenario._overrides],
        scenario._overrides,
        src,
        scenario._source,
        scenario.base_dir,
        name,
        None if name == RESERVED_VARIANT else f"variant {name!r}",
    )


def _source_name(scenario: Scenario) -> str:
    name = getattr(scenario, "_source_name", None)
    if isinstance(name, str):
        return name
    return str(scenario.source) if scenario.source is not None else "<scenario>"


# ==========================================================================
# Overrides (key paths)
# ==========================================================================


@dataclass(frozen=True)
class _Override:
    label: str
    """How the user wrote it (for messages): ``--set a.b`` or ``variants[v].set."a.b"``."""
    path: str
    value: Any


def _parse_override(text: str, problems: list[tuple[str, str]]) -> _Override | None:
    if not isinstance(text, str) or "=" not in text:
        problems.append((f"--set {text}", "expected key.path=value"))
        return None
    key, _, value_text = text.partition("=")
    key = key.strip()
    if not key:
        problems.append((f"--set {text}", "the key path before '=' is empty"))
        return None
    return _Override(f"--set {key}", key, _toml_value(value_text))


def _toml_value(text: str) -> Any:
    """``text`` read as a TOML value, or the text itself (stripped) when it is not one."""
    try:
        return tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def _apply(data: dict[str, Any], ov: _Override, problems: list[tuple[str, str]]) -> None:
    segments = ov.path.split(".")
    if any(not s.strip() for s in segments):
        problems.append((ov.label, "empty key in the path (two dots, or a leading/trailing dot)"))
        return
    patch: Any = ov.value
    for seg in reversed(segments):
        patch = {seg.strip(): patch}
    errors: list[str] = []
    _merge(data, Scenario, patch, "", errors)
    problems.extend((ov.label, e) for e in errors)


def _merge(node: Any, tp: Any, patch: dict[str, Any], where: str, errors: list[str]) -> Any:
    """Merge ``patch`` into ``node`` (data of schema type ``tp``); return the new node."""
    kind = _kind(tp)
    if kind == "seq":
        item = _item(tp)
        if not isinstance(node, list):
            errors.append(f"{where or 'the file'} has no entries to select from")
            return node
        for key, sub in patch.items():
            i = _select(node, key, where, errors)
            if i is None:
                continue
            here = f"{where}[{key}]"
            if isinstance(sub, dict) and _kind(item) in ("model", "union", "seq", "map"):
                node[i] = _merge(node[i], item, sub, here, errors)
            else:
                node[i] = copy.deepcopy(sub)
        return node
    if kind == "map":
        out = node if isinstance(node, dict) else {}
        for key, sub in patch.items():
            out[key] = copy.deepcopy(sub)
        return out
    if (
        kind == "union"
        and "kind" in patch
        and not (isinstance(node, dict) and node.get("kind") == patch["kind"])
    ):
        return copy.deepcopy(patch)  # a new kind of behaviour: a fresh table
    out = node if isinstance(node, dict) else {}
    for key, sub in patch.items():
        child, keys = _field(tp, out, key)
        if child is None:
            hint = _did_you_mean(key, keys) or f"; valid keys: {', '.join(keys)}"
            errors.append(f"unknown key {key!r} in {where or 'the top level'}{hint}")
            continue
        here = f"{where}.{key}" if where else key
        if isinstance(sub, dict) and _kind(child) != "leaf":
            out[key] = _merge(out.get(key), child, sub, here, errors)
        elif isinstance(sub, dict):
            errors.append(f"{here} is a value, not a table: cannot set {', '.join(sub)} in it")
        else:
            out[key] = copy.deepcopy(sub)
    return out


def _select(node: list[Any], key: str, where: str, errors: list[str]) -> int | None:
    if key.isdigit():
        i = int(key)
        if i < len(node):
            return i
        n = len(node)
        errors.append(f"index {i} is out of range: {where} has {n} entr{'y' if n == 1 else 'ies'}")
        return None
    names = [e.get("name") for e in node if isinstance(e, dict)]
    for i, e in enumerate(node):
        if isinstance(e, dict) and e.get("name") == key:
            return i
    str_names = [n for n in names if isinstance(n, str)]
    if str_names:
        errors.append(
            f"no entry named {key!r} in {where} (names: {', '.join(str_names)})"
            f"{_did_you_mean(key, str_names)}"
        )
    else:
        errors.append(f"the entries of {where} have no names: use an index (0-{len(node) - 1})")
    return None


# -- the schema as a tree of types ---------------------------------------------


def _unwrap(tp: Any) -> Any:
    """Strip ``Annotated`` and ``| None``."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
            continue
        if origin in (Union, types.UnionType):
            args = [a for a in get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
                continue
        return tp


def _is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _kind(tp: Any) -> str:
    tp = _unwrap(tp)
    if _is_model(tp):
        return "model"
    origin = get_origin(tp)
    if origin in (Union, types.UnionType) and all(
        _is_model(_unwrap(a)) for a in get_args(tp) if a is not type(None)
    ):
        return "union"
    if origin in (tuple, list):
        return "seq"
    if origin is dict:
        return "map"
    return "leaf"


def _item(tp: Any) -> Any:
    args = get_args(_unwrap(tp))
    return args[0] if args else Any


def _fields(model: Any) -> dict[str, Any]:
    return {(f.alias or n): f.annotation for n, f in model.model_fields.items()}


def _members(tp: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for member in get_args(_unwrap(tp)):
        m = _unwrap(member)
        if _is_model(m) and "kind" in m.model_fields:
            for tag in get_args(m.model_fields["kind"].annotation):
                out[str(tag)] = m
    return out


def _member_for(tp: Any, node: Any) -> Any:
    if isinstance(node, dict):
        return _members(tp).get(node.get("kind"))  # type: ignore[arg-type]
    return None


def _field(tp: Any, node: Any, key: str) -> tuple[Any, list[str]]:
    """(schema type of ``key`` in a table of type ``tp`` holding ``node``, valid keys)."""
    tp = _unwrap(tp)
    if _kind(tp) == "union":
        member = _member_for(tp, node)
        if member is None:
            merged: dict[str, Any] = {}
            for m in dict.fromkeys(_members(tp).values()):
                merged.update(_fields(m))
            return merged.get(key), list(merged)
        tp = member
    if _kind(tp) == "model":
        fields = _fields(tp)
        return fields.get(key), list(fields)
    return None, []


def _did_you_mean(key: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(key, list(options), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


# ==========================================================================
# Pydantic errors → (key path, message)
# ==========================================================================


def _path(loc: Sequence[str | int], data: Any) -> tuple[str, Any, Any]:
    """(readable key path, schema type of the parent of the last element, its data)."""
    tp: Any = Scenario
    node: Any = data
    out = ""
    parent_tp: Any = Scenario
    parent_node: Any = data
    for el in loc:
        if tp is not None and _kind(tp) == "union":
            members = _members(tp)
            if (
                isinstance(el, str)
                and el in members
                and not (isinstance(node, dict) and el in node)
            ):
                tp = members[el]  # pydantic's tag of the chosen member: not a key
                continue
            tp = _member_for(tp, node) or tp
        parent_tp, parent_node = tp, node
        kind = "leaf" if tp is None else _kind(tp)
        if isinstance(el, int):
            entry = node[el] if isinstance(node, list) and 0 <= el < len(node) else None
            label: str | int = el
            if isinstance(entry, dict) and isinstance(entry.get("name"), str) and entry["name"]:
                label = entry["name"]
            out += f"[{label}]"
            tp = _item(tp) if kind == "seq" else None
            node = entry
            continue
        if kind == "map":
            out += f"[{json.dumps(el)}]"
            tp = _item_of_map(tp)
        else:
            out += f".{el}" if out else el
            tp = _field(tp, node, el)[0] if kind in ("model", "union") else None
        node = node.get(el) if isinstance(node, dict) else None
    return out, parent_tp, parent_node


def _item_of_map(tp: Any) -> Any:
    args = get_args(_unwrap(tp))
    return args[1] if len(args) == 2 else Any


def _problems_of(exc: ValidationError, data: Any) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        kind = err["type"]
        ctx = err.get("ctx") or {}
        if kind == PROBLEMS_ERROR:
            for rel, msg in ctx["problems"]:
                out.append((_path((*loc, *rel), data)[0], msg))
            continue
        value = err.get("input")
        if (
            kind == "too_short"
            and isinstance(value, (list, tuple))
            and len(value) >= int(ctx.get("min_length", 0))
        ):
            continue  # pydantic counts only the entries that validated: reported already
        path, parent_tp, parent_node = _path(loc, data)
        if kind == "extra_forbidden":
            key = str(loc[-1])
            _, keys = _field(parent_tp, parent_node, "")
            hint = _did_you_mean(key, keys)
            out.append((path, f"unknown key{hint or '; valid keys: ' + ', '.join(keys)}"))
        elif kind == "union_tag_invalid":
            tags = ", ".join(repr(t) for t in _members(_field_for_loc(loc, data)))
            out.append((f"{path}.kind", f"must be one of {tags}, got {_show(ctx.get('tag'))}"))
        elif kind == "union_tag_not_found":
            tags = ", ".join(repr(t) for t in _members(_field_for_loc(loc, data)))
            out.append((f"{path}.kind", f"required key is missing: one of {tags}"))
        else:
            out.append((path, _message(err)))
    return out


def _field_for_loc(loc: Sequence[str | int], data: Any) -> Any:
    """The schema type at ``loc`` (for union errors, which sit on the union itself)."""
    _, parent_tp, parent_node = _path(loc, data)
    last = loc[-1] if loc else None
    if isinstance(last, str):
        return _field(parent_tp, parent_node, last)[0]
    return _item(parent_tp)


_BOUNDS = {
    "greater_than": ("gt", ">"),
    "greater_than_equal": ("ge", "≥"),
    "less_than": ("lt", "<"),
    "less_than_equal": ("le", "≤"),
}


def _message(err: Any) -> str:
    kind: str = err["type"]
    ctx: dict[str, Any] = err.get("ctx") or {}
    value = err.get("input")
    got = f", got {_show(value)}"
    if kind == "missing":
        return "required key is missing"
    if kind in ("float_type", "float_parsing"):
        return "must be a number" + got
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return "must be a whole number" + got
    if kind in ("bool_type", "bool_parsing"):
        return "must be true or false" + got
    if kind == "string_type":
        return "must be a string" + got
    if kind in ("tuple_type", "list_type"):
        return "must be an array" + got
    if kind in ("dict_type", "model_type", "model_attributes_type"):
        return "must be a table" + got
    if kind in ("too_short", "too_long"):
        n = ctx.get("min_length" if kind == "too_short" else "max_length")
        limit = "at least" if kind == "too_short" else "at most"
        size = f"{len(value)}: " if isinstance(value, (list, tuple, dict)) else ""
        return f"must have {limit} {n} value{'' if n == 1 else 's'}, got {size}{_show(value)}"
    if kind == "string_too_short":
        return "must not be empty"
    if kind in _BOUNDS:
        key, sym = _BOUNDS[kind]
        return f"must be {sym} {_show(ctx.get(key))}{got}"
    if kind == "finite_number":
        return "must be finite" + got
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')}{got}"
    if kind in ("value_error", "assertion_error") and "error" in ctx:
        return str(ctx["error"])
    return f"{err['msg']}{got}"


def _show(value: Any, limit: int = 60) -> str:
    """A value as TOML would write it (shortened)."""
    text = _toml(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return f"{value:g}" if float(f"{value:g}") == value else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    return repr(value)


# ==========================================================================
# Building worlds
# ==========================================================================


def seed_stream(seed: int, *labels: str) -> np.random.SeedSequence:
    """The seed sequence of one random process (see the module docstring)."""
    key = tuple(
        int.from_bytes(hashlib.sha256(label.encode("utf-8")).digest()[:4], "little")
        for label in labels
    )
    return np.random.SeedSequence(seed, spawn_key=key)


_T = TypeVar("_T")


def _attempt(problems: list[tuple[str, str]], where: str, make: Callable[[], _T]) -> _T | None:
    try:
        return make()
    except (ValueError, TypeError, OSError) as exc:
        problems.append((where, str(exc)))
        return None


def _vec3(v: Sequence[float]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def build_world(scenario: Scenario) -> World:
    """A fresh :class:`~flexfollow.sim.world.World` for one run of ``scenario``.

    Controllers, links and noise generators hold state, so every call builds
    new ones; the seeds come from ``scenario.scenario.seed`` (module docstring).

    Raises:
        ScenarioError: a part could not be built (e.g. a malformed track file),
            with the key path of the part.
    """
    seed = scenario.scenario.seed
    problems: list[tuple[str, str]] = []
    current: OceanCurrent | None = None
    wind: Wind | None = None
    env = scenario.environment
    if env is not None:
        if any(env.current_ned_mps) or env.current_walk_std_mps > 0.0:
            current = _attempt(
                problems,
                "environment",
                lambda: OceanCurrent.from_std(
                    env.current_ned_mps,
                    env.current_walk_std_mps,
                    env.current_time_constant_s,
                    seed=seed_stream(seed, "environment", "current"),
                ),
            )
        if any(env.wind_ned_mps) or env.wind_gust_std_mps > 0.0:
            wind = _attempt(
                problems,
                "environment",
                lambda: Wind.from_std(
                    env.wind_ned_mps,
                    env.wind_gust_std_mps,
                    env.wind_time_constant_s,
                    seed=seed_stream(seed, "environment", "wind"),
                ),
            )
    vehicles: dict[str, Vehicle] = {}
    bodies: list[Body] = []
    for v in scenario.vehicles:
        body = _body(scenario, v, seed, vehicles, problems)
        if body is not None:
            bodies.append(body)

    tows: list[Tow] = []
    current_speed = 0.0 if env is None else math.hypot(*env.current_ned_mps)
    for i, t in enumerate(scenario.tows):
        where = f"tows[{i}]"
        cable = _attempt(problems, where, t.cable)
        va, vb = vehicles.get(t.a), vehicles.get(t.b)
        if cable is None or va is None or vb is None:
            continue
        for end, veh in (("a", va), ("b", vb)):
            if not veh.planar:
                problems.append(
                    (
                        f"{where}.{end}",
                        f"{getattr(t, end)!r} is not a surface vehicle: the sweep "
                        "cable is a floating (planar) line",
                    )
                )
        speed = max(va.max_speed, vb.max_speed) + current_speed
        stable = cable.max_step(speed)
        if stable < scenario.scenario.step_s:
            problems.append(
                (
                    where,
                    f"the line is unstable at step_s = {scenario.scenario.step_s:g} s: up to "
                    f"{speed:.3g} m/s through the water RK4 needs a step ≤ {stable:.3g} s; lower "
                    "step_s or soften the line (stiffness_n, mass_per_length_kg_per_m)",
                )
            )
            continue
        bight = None if t.bight_ned is None else np.array(t.bight_ned)
        tow = _attempt(problems, where, lambda: Tow(t.a, t.b, cable, bight=bight))  # noqa: B023
        if tow is not None:
            tows.append(tow)

    world: World | None = None
    if not problems:
        world = _attempt(
            problems,
            "",
            lambda: World(
                bodies, dt=scenario.scenario.step_s, current=current, wind=wind, tows=tows
            ),
        )
    if problems or world is None:
        variant = scenario.variant_name
        raise ScenarioError(
            _source_name(scenario),
            problems,
            context=None if variant == RESERVED_VARIANT else f"variant {variant!r}",
        )
    return world


def run(scenario: Scenario) -> SimResult:
    """Build a world for ``scenario`` and run it for ``scenario.duration_s``."""
    return build_world(scenario).run(scenario.scenario.duration_s)


def _body(
    sc: Scenario,
    v: VehicleConfig,
    seed: int,
    vehicles: dict[str, Vehicle],
    problems: list[tuple[str, str]],
) -> Body | None:
    where = f"vehicles[{v.name}]"
    n_before = len(problems)
    if v.prescribed:
        assert v.behaviour is not None
        beh = v.behaviour
        traj = _attempt(problems, f"{where}.behaviour", lambda: _trajectory(sc, v, beh))
        if traj is None:
            return None
        return _attempt(problems, where, lambda: Body(v.name, trajectory=traj))

    assert v.model is not None
    factory = MODELS[v.model]
    vehicle = _attempt(problems, f"{where}.model", lambda: factory(v.command_delay_s))
    if vehicle is None:
        return None
    vehicles[v.name] = vehicle
    noise = None
    if v.navigation_noise is not None:
        nn = v.navigation_noise
        noise = _attempt(
            problems,
            f"{where}.navigation_noise",
            lambda: GnssNoise(
                nn.sigma_horizontal_m,
                nn.sigma_vertical_m,
                seed=seed_stream(seed, "vehicles", v.name, "navigation_noise"),
                time_constant=nn.time_constant_s,
            ),
        )
    controller: Controller | None
    link: LeaderLink | None = None
    schedule: tuple[FormationChange, ...] = ()
    f = v.follow
    if f is None:
        assert v.behaviour is not None
        beh = v.behaviour
        controller = _attempt(problems, f"{where}.behaviour", lambda: _steered(beh))
    else:
        builder = CONTROLLERS[f.controller]
        controller = _attempt(
            problems,
            f"{where}.follow",
            lambda: builder(f, vehicle, seed_stream(seed, "vehicles", v.name, "controller")),
        )
        if f.link is not None:
            cfg = f.link
            link = _attempt(problems, f"{where}.follow.link", lambda: _link(cfg, seed, v.name))
        sched = _attempt(problems, f"{where}.follow.schedule", lambda: _schedule(f))
        schedule = sched or ()
    if len(problems) > n_before or controller is None:
        return None
    return _attempt(
        problems,
        f"{where}.follow" if f is not None else where,
        lambda: Body(
            v.name,
            vehicle=vehicle,
            controller=controller,
            position=np.array(v.position_ned_m),
            heading=math.radians(v.heading_deg),
            speed=v.speed_mps,
            leader=None if f is None else f.leader,
            link=link,
            navigation_noise=noise,
            avoid=() if f is None else f.avoid,
            schedule=schedule,
        ),
    )


def _steered(beh: Any) -> Controller:
    match beh:
        case RouteBehaviour():
            speeds = beh.speed_mps[0] if len(beh.speed_mps) == 1 else list(beh.speed_mps)
            return WaypointRoute(
                np.array(beh.waypoints_ned_m),
                speeds,
                beh.lookahead_m,
                beh.acceptance_radius_m,
                beh.loop,
                vertical_gain=beh.vertical_gain_per_s,
                max_vertical_rate=beh.max_vertical_rate_mps,
            )
        case LawnmowerBehaviour():
            return Lawnmower(
                np.array(beh.origin_ned_m),
                beh.heading_deg,
                beh.leg_length_m,
                beh.spacing_m,
                beh.legs,
                beh.speed_mps,
                lookahead=beh.lookahead_m,
                acceptance_radius=beh.acceptance_radius_m,
                side=beh.side,
                transfer_speed=beh.transfer_speed_mps,
                vertical_gain=beh.vertical_gain_per_s,
                max_vertical_rate=beh.max_vertical_rate_mps,
            )
        case ScriptedBehaviour():
            return Scripted(
                [ScriptEntry(o.t_s, o.course_deg, o.speed_mps, o.depth_m) for o in beh.orders],
                depth_gain=beh.depth_gain_per_s,
                max_vertical_rate=beh.max_vertical_rate_mps,
            )
    raise TypeError(f"not a steered behaviour: {beh!r}")  # unreachable after validation


def _trajectory(sc: Scenario, v: VehicleConfig, beh: Any) -> Trajectory:
    match beh:
        case ConstantVelocityBehaviour():
            return ConstantVelocity(_vec3(v.position_ned_m), _vec3(beh.velocity_ned_mps))
        case CircleBehaviour():
            return Circle(
                _vec3(beh.centre_ned_m),
                beh.radius_m,
                beh.speed_mps,
                clockwise=beh.clockwise,
                start_angle_deg=beh.start_angle_deg,
            )
        case TrackBehaviour():
            ref = beh.reference_lat_lon_alt
            return RecordedTrack.from_csv(
                sc.resolve(beh.csv), reference=None if ref is None else list(ref)
            )
    raise TypeError(f"not a prescribed trajectory: {beh!r}")  # unreachable after validation


def _link(cfg: LinkConfig, seed: int, name: str) -> LeaderLink:
    noise = None
    if cfg.gnss_sigma_horizontal_m > 0.0 or cfg.gnss_sigma_vertical_m > 0.0:
        noise = GnssNoise(
            cfg.gnss_sigma_horizontal_m,
            cfg.gnss_sigma_vertical_m,
            seed=seed_stream(seed, "vehicles", name, "link_gnss"),
            time_constant=cfg.gnss_time_constant_s,
        )
    return LeaderLink(
        cfg.rate_hz,
        latency=cfg.latency_s,
        jitter=cfg.jitter_s,
        loss=cfg.loss,
        include_velocity=cfg.include_velocity,
        position_noise=noise,
        seed=seed_stream(seed, "vehicles", name, "link"),
        duplicate=cfg.duplicate,
        jitter_kind=cfg.jitter_kind,
        include_heading=cfg.include_heading,
        velocity_noise_std=cfg.velocity_noise_std_mps,
    )


def _schedule(f: FollowConfig) -> tuple[FormationChange, ...]:
    d, psi, phi = f.distance_m, f.bearing_deg, f.elevation_deg
    out = []
    for e in f.schedule:
        d = d if e.distance_m is None else e.distance_m
        psi = psi if e.bearing_deg is None else e.bearing_deg
        phi = phi if e.elevation_deg is None else e.elevation_deg
        out.append(FormationChange(Formation(d, psi, phi), time=e.time_s, leader_leg=e.leader_leg))
    return tuple(out)


# ==========================================================================
# What the command line needs to know about a scenario
# ==========================================================================


def followers(scenario: Scenario) -> list[tuple[str, str, float]]:
    """(follower, its leader, its u_max [m/s]) for every follower, in file order.

    ``u_max`` is ``follow.u_max_mps`` or, when left out, the model's ``max_speed``.
    """
    out = []
    for v in scenario.vehicles:
        f = v.follow
        if f is None:
            continue
        if f.u_max_mps is not None:
            u_max = f.u_max_mps
        else:
            assert v.model is not None
            u_max = MODELS[v.model](v.command_delay_s).max_speed
        out.append((v.name, f.leader, u_max))
    return out


def leader_events(scenario: Scenario, result: SimResult) -> dict[str, tuple[float, ...]]:
    """Times [s] of each behaviour leader's events in a run: the switches of
    the active leg of a route or lawnmower, the orders after t = 0 of a
    scripted leader. Prescribed trajectories and followers have none.

    The leg switches are replayed from the recorded (true) positions with
    the route's own rule (within ``acceptance_radius_m`` of the leg's end, or
    past it along track); with navigation noise on the leader the run itself
    switched on the noisy positions, so a switch may differ by a step or two.
    """
    out: dict[str, tuple[float, ...]] = {}
    for v in scenario.vehicles:
        beh = v.behaviour
        if beh is None or v.name not in result.names:
            continue
        if isinstance(beh, ScriptedBehaviour):
            end = float(result.time[-1])
            out[v.name] = tuple(o.t_s for o in beh.orders if 0.0 < o.t_s <= end)
        elif isinstance(beh, (RouteBehaviour, LawnmowerBehaviour)):
            route = _steered(beh)
            assert isinstance(route, WaypointRoute)
            out[v.name] = _leg_switches(route, result.time, result[v.name].position)
    return out


def _leg_switches(
    route: WaypointRoute, time: np.ndarray, position: np.ndarray
) -> tuple[float, ...]:
    wp = route.waypoints
    n_wp = wp.shape[0]
    xy = position[:-1, :2]  # the world steers on every sample but the last
    events: list[float] = []
    leg, k0 = 0, 0
    r2 = route.acceptance_radius**2
    visits = 0
    while k0 < xy.shape[0] and visits <= route.n_legs:
        a, b = wp[leg, :2], wp[(leg + 1) % n_wp, :2]
        seg = b - a
        length = float(np.hypot(*seg))
        rel = xy[k0:]
        along = (rel - a) @ (seg / length)
        done = (np.sum((rel - b) ** 2, axis=1) <= r2) | (along >= length)
        hits = np.flatnonzero(done)
        if hits.size == 0:
            break
        k1 = k0 + int(hits[0])
        visits = visits + 1 if k1 == k0 else 0
        if leg + 1 < route.n_legs:
            leg += 1
        elif route.loop:
            leg = 0
        else:
            break  # finished: no leg after the last
        events.append(float(time[k1]))
        k0 = k1
    return tuple(events)
