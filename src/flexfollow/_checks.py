"""Boundary validation shared by every public constructor and function.

Every error names the field (``where``) and the offending value, so a user
reading a traceback from a scenario file or a robot log knows what to fix.
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

T = TypeVar("T")


def unchecked(cls: type[T], **fields: Any) -> T:
    """A frozen dataclass ``cls`` with ``fields`` (every one of them) set directly,
    without ``__init__``'s per-field ``object.__setattr__`` and without
    ``__post_init__``'s checks: for the per-step constructors (states, commands, the
    law's and the estimator's outputs), whose arguments are valid by construction
    (a third of the cost of ``cls(...)``). The same object ``cls(**fields)`` makes."""
    obj = object.__new__(cls)
    obj.__dict__.update(fields)
    return obj


def finite(where: str, value: Any) -> float:
    """Return ``value`` as a float, refusing non-numbers and NaN/inf."""
    if isinstance(value, bool):
        raise TypeError(f"{where} must be a number, got the bool {value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{where} must be a number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{where} must be finite, got {value!r}")
    return out


def at_least(where: str, value: Any, low: float, *, strict: bool = False) -> float:
    out = finite(where, value)
    if out < low or (strict and out == low):
        rel = ">" if strict else "≥"
        raise ValueError(f"{where} must be {rel} {low:g}, got {value!r}")
    return out


def between(where: str, value: Any, low: float, high: float) -> float:
    out = finite(where, value)
    if not low <= out <= high:
        raise ValueError(f"{where} must lie in [{low:g}, {high:g}], got {value!r}")
    return out


def vector(where: str, value: Any, *, batch: bool = False) -> FloatArray:
    """A finite float array of shape (3,) (or (N, 3) when ``batch``)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{where} must be an array of numbers, got {value!r}") from None
    ok_shape = arr.shape == (3,) or (batch and arr.ndim == 2 and arr.shape[1] == 3)
    if not ok_shape:
        want = "(3,) or (N, 3)" if batch else "(3,)"
        raise ValueError(f"{where} must have shape {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where} must be finite, got {arr.tolist()!r}")
    return arr


def vector3(where: str, value: Any) -> tuple[float, float, float]:
    """Fast path for a single (3,) vector: a tuple of three finite floats."""
    if isinstance(value, np.ndarray):
        if value.shape != (3,):
            raise ValueError(f"{where} must have shape (3,), got shape {value.shape}")
        a, b, c = value.tolist()
    else:
        try:
            a, b, c = value
        except (TypeError, ValueError):
            raise ValueError(f"{where} must be three numbers (x, y, z), got {value!r}") from None
    try:
        a, b, c = float(a), float(b), float(c)
    except (TypeError, ValueError):
        raise TypeError(f"{where} must be three numbers, got {value!r}") from None
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
        raise ValueError(f"{where} must be finite, got {[a, b, c]!r}")
    return a, b, c


def choice(where: str, value: Any, enum_type: Any) -> Any:
    """Convert a string (or the enum itself) into a member of ``enum_type``."""
    if isinstance(value, enum_type):
        return value
    try:
        return enum_type(value)
    except ValueError:
        allowed = ", ".join(repr(m.value) for m in enum_type)
        raise ValueError(f"{where} must be one of {allowed}, got {value!r}") from None


class NotUtf8(ValueError):
    """Bytes that are not UTF-8 text, located: 1-based ``line`` and ``column``
    (in characters) of the first bad byte, the byte and the codec's reason."""

    def __init__(self, line: int, column: int, byte: int, reason: str) -> None:
        self.line, self.column, self.byte, self.reason = line, column, byte, reason
        super().__init__(self.describe())

    def describe(self, *, line: bool = True) -> str:
        """The message; without the line where the caller names it itself."""
        where = f"line {self.line}, column {self.column}" if line else f"column {self.column}"
        return (
            f"not UTF-8 text: byte 0x{self.byte:02x} at {where} ({self.reason}); "
            "save the file as UTF-8"
        )


def utf8_text(data: bytes) -> str:
    """``data`` decoded as UTF-8 (a file's contents), without the byte-order mark
    some editors put first (Notepad, Excel's "CSV UTF-8"): it is no part of the
    text, and left in it would be read as part of the first key or column name.

    Raises:
        NotUtf8: where the first byte that is not UTF-8 is.
    """
    try:
        return data.decode("utf-8").removeprefix("\ufeff")
    except UnicodeDecodeError as exc:
        start = data.rfind(b"\n", 0, exc.start) + 1
        column = len(data[start : exc.start].decode("utf-8", "replace")) + 1
        line = data.count(b"\n", 0, exc.start) + 1
        raise NotUtf8(line, column, data[exc.start], exc.reason) from None
