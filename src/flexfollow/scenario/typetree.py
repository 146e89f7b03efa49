"""The schema as a tree of types: what key paths and error locations walk.

Every function takes the schema type it starts from (a pydantic model class,
``Annotated``, ``X | None``, a tagged union of tables, a tuple of tables, a
dict), so this module needs no schema of its own.
"""

from __future__ import annotations

import difflib
import types
from collections.abc import Iterable
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import BaseModel


def unwrap(tp: Any) -> Any:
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


def is_model(tp: Any) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def kind(tp: Any) -> str:
    """``model``, ``union`` (of tables), ``seq``, ``map`` or ``leaf``."""
    tp = unwrap(tp)
    if is_model(tp):
        return "model"
    origin = get_origin(tp)
    if origin in (Union, types.UnionType) and all(
        is_model(unwrap(a)) for a in get_args(tp) if a is not type(None)
    ):
        return "union"
    if origin in (tuple, list):
        return "seq"
    if origin is dict:
        return "map"
    return "leaf"


def item(tp: Any) -> Any:
    """The entry type of a sequence."""
    args = get_args(unwrap(tp))
    return args[0] if args else Any


def model_fields(model: Any) -> dict[str, Any]:
    """Key (alias) → annotation of a model."""
    return {(f.alias or n): f.annotation for n, f in model.model_fields.items()}


def members(tp: Any) -> dict[str, Any]:
    """``kind`` tag → member table of a tagged union."""
    out: dict[str, Any] = {}
    for member in get_args(unwrap(tp)):
        m = unwrap(member)
        if is_model(m) and "kind" in m.model_fields:
            for tag in get_args(m.model_fields["kind"].annotation):
                out[str(tag)] = m
    return out


def member_for(tp: Any, node: Any) -> Any:
    """The member of a union the data ``node`` selects (None if none)."""
    if isinstance(node, dict):
        return members(tp).get(node.get("kind"))  # type: ignore[arg-type]
    return None


def field(tp: Any, node: Any, key: str) -> tuple[Any, list[str]]:
    """(schema type of ``key`` in a table of type ``tp`` holding ``node``, valid keys)."""
    tp = unwrap(tp)
    if kind(tp) == "union":
        member = member_for(tp, node)
        if member is None:
            merged: dict[str, Any] = {}
            for m in dict.fromkeys(members(tp).values()):
                merged.update(model_fields(m))
            return merged.get(key), list(merged)
        tp = member
    if kind(tp) == "model":
        fields = model_fields(tp)
        return fields.get(key), list(fields)
    return None, []


def did_you_mean(key: str, options: Iterable[str]) -> str:
    """``; did you mean 'x'?`` for a close option, else empty."""
    close = difflib.get_close_matches(key, list(options), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def item_of_map(tp: Any) -> Any:
    """The value type of a dict."""
    args = get_args(unwrap(tp))
    return args[1] if len(args) == 2 else Any
