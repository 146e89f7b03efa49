"""Errors that point at the place: key paths, TOML lines and columns, plain messages.

A problem is reported as ``file: key.path (line L, column C): message``:
the path names array entries by their ``name`` (``vehicles[follower].follow.
distance_m``), the line and column are those of the key in the file (or of
the nearest table the file writes, for a missing key), and the message says
what is wrong with the value it got.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import ValidationError

from flexfollow.scenario import typetree as tt
from flexfollow.scenario.fields import PROBLEMS_ERROR

Loc = tuple[str | int, ...]
Located = tuple[str, str, Loc]
"""(key path, message, location in the data)."""


class ScenarioError(ValueError):
    """Everything wrong with a scenario, each problem with its key path.

    Attributes:
        source: the file (or ``"<string>"``).
        problems: (key path, message) pairs; the path is ``""`` for the file
            as a whole (unreadable, TOML syntax).
        context: e.g. ``"variant 'hybrid'"`` when the problems belong to one variant.
        positions: key path → (line, column) in the file, for the paths the
            file itself writes (not those of ``--set``); the message shows them.
        given_by: key path → the override that gave its value (``--set a.b``,
            ``--seed``, a variant's ``set``), for the paths the file does not
            write; the message shows it in place of a position.
    """

    def __init__(
        self,
        source: str,
        problems: Sequence[tuple[str, str]],
        *,
        context: str | None = None,
        positions: Mapping[str, tuple[int, int]] | None = None,
        given_by: Mapping[str, str] | None = None,
    ) -> None:
        self.source = source
        self.problems = tuple(dict.fromkeys(problems))
        self.context = context
        self.positions = dict(positions or {})
        self.given_by = dict(given_by or {})
        super().__init__(self._text())

    def __reduce__(self) -> tuple[Any, ...]:  # picklable (e.g. across processes)
        return (
            _rebuild_error,
            (type(self), self.source, self.problems, self.context, self.positions, self.given_by),
        )

    def position(self, path: str) -> tuple[int, int] | None:
        """(line, column), 1-based, of the key ``path`` in the file (None if unknown)."""
        return self.positions.get(path)

    def _line(self, path: str, message: str) -> str:
        if not path:
            return message
        pos = self.positions.get(path)
        by = self.given_by.get(path)
        where = f" (line {pos[0]}, column {pos[1]})" if pos else f" (from {by})" if by else ""
        return f"{path}{where}: {message}"

    def _text(self) -> str:
        head = self.source + (f" ({self.context})" if self.context else "")
        lines = [self._line(p, m) for p, m in self.problems]
        if len(lines) == 1:
            return f"{head}: {lines[0]}"
        return f"{head}: {len(lines)} errors:\n" + "\n".join(f"  {line}" for line in lines)


def _rebuild_error(
    cls: type[ScenarioError],
    source: str,
    problems: Sequence[tuple[str, str]],
    context: str | None,
    positions: Mapping[str, tuple[int, int]],
    given_by: Mapping[str, str] | None = None,
) -> ScenarioError:
    return cls(source, problems, context=context, positions=positions, given_by=given_by)


# ==========================================================================
# Pydantic errors → (key path, message)
# ==========================================================================


def key_path(
    loc: Sequence[str | int], data: Any, root: Any
) -> tuple[str, Any, Any, tuple[str | int, ...]]:
    """(readable key path, schema type of the parent of the last element, its
    data, the location without union tags) of a pydantic ``loc`` in ``data``."""
    tp: Any = root
    node: Any = data
    out = ""
    clean: list[str | int] = []
    parent_tp: Any = root
    parent_node: Any = data
    for el in loc:
        if tp is not None and tt.kind(tp) == "union":
            members = tt.members(tp)
            if (
                isinstance(el, str)
                and el in members
                and not (isinstance(node, dict) and el in node)
            ):
                tp = members[el]  # pydantic's tag of the chosen member: not a key
                continue
            tp = tt.member_for(tp, node) or tp
        parent_tp, parent_node = tp, node
        kind = "leaf" if tp is None else tt.kind(tp)
        if isinstance(el, int):
            entry = node[el] if isinstance(node, list) and 0 <= el < len(node) else None
            label: str | int = el
            if isinstance(entry, dict) and isinstance(entry.get("name"), str) and entry["name"]:
                label = entry["name"]
            out += f"[{label}]"
            clean.append(el)
            tp = tt.item(tp) if kind == "seq" else None
            node = entry
            continue
        clean.append(el)
        if kind == "map":
            out += f".{el}" if el.isidentifier() else f"[{json.dumps(el)}]"
            tp = tt.item_of_map(tp)
        else:
            out += f".{el}" if out else el
            tp = tt.field(tp, node, el)[0] if kind in ("model", "union") else None
        node = node.get(el) if isinstance(node, dict) else None
    return out, parent_tp, parent_node, tuple(clean)


def problems_of(exc: ValidationError, data: Any, root: Any) -> list[Located]:
    """Every error of ``exc`` as (key path, message, location in the file's data)."""
    out: list[Located] = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        kind = err["type"]
        ctx = err.get("ctx") or {}
        if kind == PROBLEMS_ERROR:
            for rel, msg in ctx["problems"]:
                p, _, _, where = key_path((*loc, *rel), data, root)
                out.append((p, msg, where))
            continue
        value = err.get("input")
        if (
            kind == "too_short"
            and isinstance(value, (list, tuple))
            and len(value) >= int(ctx.get("min_length", 0))
        ):
            continue  # pydantic counts only the entries that validated: reported already
        path, parent_tp, parent_node, where = key_path(loc, data, root)
        if kind == "extra_forbidden":
            key = str(loc[-1])
            _, keys = tt.field(parent_tp, parent_node, "")
            hint = tt.did_you_mean(key, keys)
            out.append((path, f"unknown key{hint or '; valid keys: ' + ', '.join(keys)}", where))
        elif kind == "union_tag_invalid":
            tags = ", ".join(repr(t) for t in tt.members(_field_for_loc(loc, data, root)))
            out.append(
                (f"{path}.kind", f"must be one of {tags}, got {show(ctx.get('tag'))}", where)
            )
        elif kind == "union_tag_not_found":
            tags = ", ".join(repr(t) for t in tt.members(_field_for_loc(loc, data, root)))
            out.append((f"{path}.kind", f"required key is missing: one of {tags}", where))
        else:
            out.append((path, _message(err), where))
    return out


def _field_for_loc(loc: Sequence[str | int], data: Any, root: Any) -> Any:
    """The schema type at ``loc`` (for union errors, which sit on the union itself)."""
    _, parent_tp, parent_node, _ = key_path(loc, data, root)
    last = loc[-1] if loc else None
    if isinstance(last, str):
        return tt.field(parent_tp, parent_node, last)[0]
    return tt.item(parent_tp)


_BOUNDS = {
    "greater_than": ("gt", ">"),
    "greater_than_equal": ("ge", "≥"),
    "less_than": ("lt", "<"),
    "less_than_equal": ("le", "≤"),
}


_BOUND_REASONS = {
    ("kp", "le"): "k_p is the share of u_max the closing speed may take",
    ("kp", "ge"): "k_p is the share of u_max the closing speed may take",
    ("legs", "le"): "more legs than that is a typo, and a very long run",
    ("seed", "ge"): "random seeds are non-negative",
    ("step_s", "gt"): "the simulation must advance",
    ("duration_s", "gt"): "a run must last",
    ("u_max_mps", "gt"): "the follower must be able to move",
    ("acceptance_radius_m", "gt"): "a waypoint must be reachable",
    ("lookahead_m", "gt"): "a line-of-sight look-ahead of 0 steers at the track itself",
    ("ks_m", "gt"): "k_s divides the error in the closing speed",
    ("rate_hz", "gt"): "a link must report",
}
"""Why a sign bound holds, for keys whose unit alone does not say it."""

_UNITS = {"mps": "a speed", "hz": "a rate", "deg": "an angle", "m": "a distance", "s": "a time"}
"""The unit a key ends in (``distance_m``) → what the quantity is."""
_COMPOUND = frozenset({"per", "n", "kg", "mps2"})
"""Tokens before the unit that make it another one (``gain_per_s``, ``damping_n_s``)."""


def _bound_reason(loc: Sequence[str | int], bound: str, value: Any) -> str:
    """`` (why)`` for a sign or unit bound on the key at ``loc``, or ``""``."""
    key = next((p for p in reversed(loc) if isinstance(p, str)), "")
    if (key, bound) in _BOUND_REASONS:
        return f" ({_BOUND_REASONS[(key, bound)]})"
    tokens = key.split("_")
    compound = len(tokens) > 2 and tokens[-2] in _COMPOUND
    what = None if len(tokens) < 2 or compound else _UNITS.get(tokens[-1])
    if what is None or value not in (0, 0.0):
        return ""
    if bound == "ge":
        return f" ({what} is not negative)"
    if bound == "gt":
        return f" ({what} of 0 or less means nothing here)"
    return ""


def _message(err: Any) -> str:
    kind: str = err["type"]
    ctx: dict[str, Any] = err.get("ctx") or {}
    value = err.get("input")
    got = f", got {show(value)}"
    if kind == "missing":
        return "required key is missing"
    if kind in ("float_type", "float_parsing"):
        return "must be a number" + got
    if kind in ("int_type", "int_parsing", "int_from_float"):
        if isinstance(value, float) and math.isfinite(value) and value == int(value):
            got = f", got {value!r} (a float: write it as an integer, {int(value)})"  # not "got 3"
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
        return f"must have {limit} {n} value{'' if n == 1 else 's'}, got {size}{show(value)}"
    if kind == "string_too_short":
        return "must not be empty"
    if kind in _BOUNDS:
        key, sym = _BOUNDS[kind]
        why = _bound_reason(err.get("loc", ()), key, ctx.get(key))
        return f"must be {sym} {show(ctx.get(key))}{why}{got}"
    if kind == "finite_number":
        return "must be finite" + got
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')}{got}"
    if kind in ("value_error", "assertion_error") and "error" in ctx:
        return str(ctx["error"])
    return f"{err['msg']}{got}"


def show(value: Any, limit: int = 60) -> str:
    """A value as TOML would write it (shortened)."""
    text = toml_text(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def toml_text(value: Any) -> str:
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
        return "[" + ", ".join(toml_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_text(v)}" for k, v in value.items()) + " }"
    return repr(value)


# ==========================================================================
# Where a key is in the TOML text
# ==========================================================================

_KEY = re.compile(r'\s*("(?:[^"\\]|\\.)*"|\'[^\']*\'|[A-Za-z0-9_-]+)\s*')


def _split_key(text: str) -> list[str] | None:
    """A dotted TOML key as its parts (quoted parts unquoted); None if malformed."""
    parts: list[str] = []
    rest = text
    while True:
        m = _KEY.match(rest)
        if m is None:
            return None
        token = m.group(1)
        if token[0] == '"':
            try:
                token = json.loads(token)
            except ValueError:
                return None
        elif token[0] == "'":
            token = token[1:-1]
        parts.append(token)
        rest = rest[m.end() :]
        if not rest:
            return parts
        if rest[0] != ".":
            return None
        rest = rest[1:]


def _balance(text: str) -> int:
    """Open brackets minus closed ones outside strings and comments."""
    depth = 0
    quote: str | None = None
    i = 0
    while i < len(text):
        ch = text[i]
        if quote:
            if ch == "\\" and quote == '"':
                i += 1
            elif ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            break
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        i += 1
    return depth


_INLINE_KEY = re.compile(r"[{,]\s*([A-Za-z0-9_-]+)\s*=")


def toml_positions(text: str) -> dict[Loc, tuple[int, int]]:
    """(line, column) of every key and table header in TOML ``text``, by location.

    Locations are as pydantic gives them: keys as strings, entries of an
    array of tables as their 0-based index (``("vehicles", 1, "follow",
    "distance_m")``). Keys of an inline table on one line are found too;
    entries of arrays of inline tables are not (their array key stands in).
    The text must be valid TOML (it is parsed first).
    """
    out: dict[Loc, tuple[int, int]] = {}
    counts: dict[Loc, int] = {}
    current: Loc = ()
    depth = 0
    for lineno, line in enumerate(text.splitlines(), 1):
        if depth > 0:  # inside a multi-line array or inline table
            depth += _balance(line)
            continue
        stripped = line.lstrip()
        col = len(line) - len(stripped) + 1
        if not stripped or stripped[0] == "#":
            continue
        if stripped.startswith("[["):
            keys = _split_key(stripped[2 : stripped.find("]]")])
            if keys is None:
                continue
            full = (*_resolve(keys[:-1], counts), keys[-1])
            counts[full] = counts.get(full, -1) + 1
            current = (*full, counts[full])
            out.setdefault(full, (lineno, col))
            out[current] = (lineno, col)
            continue
        if stripped.startswith("["):
            keys = _split_key(stripped[1 : stripped.find("]")])
            if keys is not None:
                current = _resolve(keys, counts)
                out.setdefault(current, (lineno, col))
            continue
        key_text, eq, value = stripped.partition("=")
        keys = _split_key(key_text) if eq else None
        if keys is None:
            continue
        loc = (*current, *keys)
        out[loc] = (lineno, col)
        start = col + len(key_text) + 1
        if value.lstrip().startswith("{"):
            for m in _INLINE_KEY.finditer(value):
                out.setdefault((*loc, m.group(1)), (lineno, start + m.start(1)))
        depth = _balance(value)
    return out


def _resolve(keys: Sequence[str], counts: Mapping[Loc, int]) -> Loc:
    """A header's keys as a location: arrays of tables enter their last entry."""
    loc: list[str | int] = []
    for key in keys:
        loc.append(key)
        n = counts.get(tuple(loc))
        if n is not None:
            loc.append(n)
    return tuple(loc)


def position_of(loc: Loc, positions: Mapping[Loc, tuple[int, int]]) -> tuple[int, int] | None:
    """The position of ``loc`` or, when the file does not write it, of its nearest parent."""
    for n in range(len(loc), 0, -1):
        pos = positions.get(loc[:n])
        if pos is not None:
            return pos
    return None
