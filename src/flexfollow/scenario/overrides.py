"""Key-path overrides: ``--set key.path=value``, ``--seed``, a variant's ``set``.

**Key paths.** Dot-separated keys from the top of the file; an array of
tables is entered by an entry's ``name`` or by its 0-based index
(``vehicles.follower.follow.gains.k0_m``, ``vehicles.1.heading_deg``,
``tows.0.length_m``). Missing optional tables are created on the way
(``vehicles.follower.follow.link.loss=0.1`` adds a link table, which then
still needs its required ``rate_hz``). A table value is merged key by key
(``gains = {kp = 0.5}`` changes only ``kp``), except that a behaviour table
with a different ``kind`` replaces the old one; any other value (number,
string, array) replaces what was there.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass
from typing import Any

from flexfollow.scenario import typetree as tt


@dataclass(frozen=True)
class Override:
    """One ``key.path=value`` assignment (``--set``, ``--seed`` or a variant's ``set``)."""

    label: str
    """How the user wrote it (for messages): ``--set a.b`` or ``variants[v].set."a.b"``."""
    path: str
    value: Any
    from_variant: bool = False
    """Given by a variant's ``set`` (applied before the command line's)."""


def parse_override(text: str, problems: list[tuple[str, str]]) -> Override | None:
    if not isinstance(text, str) or "=" not in text:
        problems.append((f"--set {text}", "expected key.path=value"))
        return None
    key, _, value_text = text.partition("=")
    key = key.strip()
    if not key:
        problems.append((f"--set {text}", "the key path before '=' is empty"))
        return None
    return Override(f"--set {key}", key, toml_value(value_text))


def toml_value(text: str) -> Any:
    """``text`` read as a TOML value, or the text itself (stripped) when it is not one."""
    try:
        return tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        return text.strip()


def apply(data: dict[str, Any], root: Any, ov: Override, problems: list[tuple[str, str]]) -> None:
    """Apply ``ov`` to the raw file ``data`` (schema type ``root``), appending problems."""
    segments = ov.path.split(".")
    if any(not s.strip() for s in segments):
        problems.append((ov.label, "empty key in the path (two dots, or a leading/trailing dot)"))
        return
    patch: Any = ov.value
    for seg in reversed(segments):
        patch = {seg.strip(): patch}
    errors: list[str] = []
    _merge(data, root, patch, "", errors)
    problems.extend((ov.label, e) for e in errors)


def _merge(node: Any, tp: Any, patch: dict[str, Any], where: str, errors: list[str]) -> Any:
    """Merge ``patch`` into ``node`` (data of schema type ``tp``); return the new node."""
    node_kind = tt.kind(tp)
    if node_kind == "seq":
        entry_tp = tt.item(tp)
        if not isinstance(node, list):
            errors.append(f"{where or 'the file'} has no entries to select from")
            return node
        for key, sub in patch.items():
            i = _select(node, key, where, errors)
            if i is None:
                continue
            here = f"{where}[{key}]"
            if isinstance(sub, dict) and tt.kind(entry_tp) in ("model", "union", "seq", "map"):
                node[i] = _merge(node[i], entry_tp, sub, here, errors)
            else:
                node[i] = copy.deepcopy(sub)
        return node
    if node_kind == "map":
        out = node if isinstance(node, dict) else {}
        for key, sub in patch.items():
            out[key] = copy.deepcopy(sub)
        return out
    if (
        node_kind == "union"
        and "kind" in patch
        and not (isinstance(node, dict) and node.get("kind") == patch["kind"])
    ):
        return copy.deepcopy(patch)  # a new kind of behaviour: a fresh table
    out = node if isinstance(node, dict) else {}
    for key, sub in patch.items():
        child, keys = tt.field(tp, out, key)
        if child is None:
            hint = tt.did_you_mean(key, keys) or f"; valid keys: {', '.join(keys)}"
            errors.append(f"unknown key {key!r} in {where or 'the top level'}{hint}")
            continue
        here = f"{where}.{key}" if where else key
        if isinstance(sub, dict) and tt.kind(child) != "leaf":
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
            f"{tt.did_you_mean(key, str_names)}"
        )
    else:
        errors.append(f"the entries of {where} have no names: use an index (0-{len(node) - 1})")
    return None
