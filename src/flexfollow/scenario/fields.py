"""Field types and helpers shared by every table of the scenario schema.

Every number is strict: ``1`` is accepted where a float is expected, but
``"1"`` and ``true`` are not, and NaN / infinity are refused. Each bound
below is physical: :data:`Distance` and the other ranged types carry, in
their error, the reason for their limit (see :func:`ranged`).

Errors of the per-table rules are raised as one pydantic error of type
:data:`PROBLEMS_ERROR` whose context carries ``problems``: a tuple of
(location relative to the table, message), so the loader can name each key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field
from pydantic_core import PydanticCustomError

Loc = tuple[str | int, ...]
Problem = tuple[Loc, str]

PROBLEMS_ERROR = "flexfollow_problems"
"""Pydantic error type that carries several located problems in its context."""

RESERVED_VARIANT = "base"
"""The name of the scenario without any variant applied."""


def raise_problems(problems: list[Problem]) -> None:
    """Raise the located problems as one pydantic error (no-op when empty)."""
    if not problems:
        return
    summary = "; ".join(
        f"{'.'.join(str(p) for p in loc) or '(top level)'}: {msg}" for loc, msg in problems
    )
    raise PydanticCustomError(
        PROBLEMS_ERROR, "{summary}", {"summary": summary, "problems": tuple(problems)}
    )


# --------------------------------------------------------------------------
# Field types
# --------------------------------------------------------------------------


def _g(value: float) -> str:
    return f"{value:g}"


def limit(high: float, reason: str, *, low: float | None = None, low_reason: str = "") -> Any:
    """A validator refusing values above ``high`` (and below ``low``), the reason in the message.

    The lower bounds that are a matter of sign (``≥ 0``, ``> 0``) stay in the
    pydantic field (``ge`` / ``gt``); this carries the physical ones.
    """

    def check(value: float) -> float:
        if abs(value) > high:
            side = "≤" if value > 0 else "≥"
            bound = high if value > 0 else -high
            raise ValueError(f"must be {side} {_g(bound)} ({reason}), got {_g(value)}")
        if low is not None and value < low:
            raise ValueError(f"must be ≥ {_g(low)} ({low_reason}), got {_g(value)}")
        return value

    return AfterValidator(check)


# -- physical limits (docs/scenarios.md, "Ranges") -------------------------------

POSITION_MAX_M = 1.0e6
"""|coordinate| [m]: beyond 1000 km a flat local NED frame misplaces points by kilometres."""
LENGTH_MAX_M = 1.0e5
"""A distance, radius, gain or look-ahead [m]: 100 km, beyond any formation or route leg."""
SPEED_MAX_MPS = 100.0
"""[m/s]: faster than any vehicle (or current, or wind) the models describe."""
TIME_MAX_S = 1.0e7
"""A duration or time constant [s]: 116 days."""
RATE_MAX_PER_S = 1.0e3
"""A gain in 1/s or a rate in Hz: a time scale below 1 ms, finer than any step."""
STD_MAX = 1.0e3
"""A noise standard deviation (m or m/s): beyond it the noise, not the vehicle, is simulated."""
ANGLE_MAX_DEG = 360.0
"""|angle| [deg]: one turn either way."""
COUNT_MAX = 10_000
"""Legs, nodes and other counts: more than that is a typo (and a very long run)."""

_POS = limit(POSITION_MAX_M, "1000 km: beyond it the flat local frame no longer holds")
_LEN = limit(LENGTH_MAX_M, "100 km: beyond any formation, route leg or gain")
_SPD = limit(SPEED_MAX_MPS, "faster than any vehicle, current or wind the models describe")
_TIME = limit(TIME_MAX_S, "116 days")
_RATE = limit(RATE_MAX_PER_S, "a time scale below 1 ms, finer than any simulation step")
_STD = limit(STD_MAX, "the noise would dwarf the motion")
_ANGLE = limit(ANGLE_MAX_DEG, "one turn either way")

_F = Field(strict=True, allow_inf_nan=False)
_NN = Field(strict=True, allow_inf_nan=False, ge=0.0)
_P = Field(strict=True, allow_inf_nan=False, gt=0.0)

Float = Annotated[float, _F]
"""Any finite number (use a ranged type below where the number has a unit)."""
Coordinate = Annotated[float, _F, _POS]
"""A NED coordinate [m]."""
Angle = Annotated[float, _F, _ANGLE]
"""An angle [deg] in [−360, 360]."""
Length = Annotated[float, _NN, _LEN]
"""A distance ≥ 0 [m]."""
PositiveLength = Annotated[float, _P, _LEN]
"""A distance > 0 [m]."""
Speed = Annotated[float, _NN, _SPD]
"""A speed ≥ 0 [m/s]."""
PositiveSpeed = Annotated[float, _P, _SPD]
"""A speed > 0 [m/s]."""
Velocity = Annotated[float, _F, _SPD]
"""A velocity component [m/s]."""
Duration = Annotated[float, _NN, _TIME]
"""A time ≥ 0 [s]."""
PositiveDuration = Annotated[float, _P, _TIME]
"""A time > 0 [s]."""
Rate = Annotated[float, _P, _RATE]
"""A gain [1/s] or a rate [Hz], > 0."""
Std = Annotated[float, _NN, _STD]
"""A standard deviation ≥ 0 (m or m/s)."""
NonNegative = Annotated[float, _NN, limit(1.0e9, "beyond any physical value of this kind")]
"""A dimensionless or other quantity ≥ 0 (stiffness, strength): at most 1e9."""
Positive = Annotated[float, _P, limit(1.0e9, "beyond any physical value of this kind")]
"""As :data:`NonNegative`, > 0."""
Fraction = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0.0, le=1.0)]
Elevation = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-90.0, le=90.0)]
Count = Annotated[int, Field(strict=True, ge=1, le=COUNT_MAX)]
"""A whole number in [1, 10 000]."""
Bool = Annotated[bool, Field(strict=True)]
Text = Annotated[str, Field(strict=True)]
Vec3 = Annotated[tuple[Coordinate, ...], Field(min_length=3, max_length=3)]
"""A NED position [m]."""
Vec2or3 = Annotated[tuple[Coordinate, ...], Field(min_length=2, max_length=3)]
"""A NED position [m], [n, e] or [n, e, d]."""
Velocity3 = Annotated[tuple[Velocity, ...], Field(min_length=3, max_length=3)]
"""A NED velocity [m/s]."""


def _check_name(value: str) -> str:
    if "." in value or "=" in value:
        raise ValueError(f"a name must not contain '.' or '=' (key paths use them), got {value!r}")
    if value.strip() != value or not value:
        raise ValueError(f"a name must be non-empty without leading/trailing spaces, got {value!r}")
    if value.isdigit():
        raise ValueError(
            f"a name must not be all digits (key paths read those as indices), got {value!r}"
        )
    return value


Name = Annotated[str, Field(strict=True, min_length=1), AfterValidator(_check_name)]
"""A vehicle or variant name: addressable in key paths (no '.', no '=', not all digits)."""


def one_or_many(value: Any) -> Any:
    """A single speed for every leg is written as a number; store it as a 1-tuple."""
    if isinstance(value, (list, tuple)):
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (value,)
    raise ValueError(f"must be a number or an array of numbers (one per leg), got {value!r}")


class Table(BaseModel):
    """A table of the file: frozen, unknown keys refused."""

    model_config = ConfigDict(frozen=True, extra="forbid")


def resolve_path(value: str, context: Any) -> Path:
    """``value`` relative to the scenario file's directory (``context["base_dir"]``)."""
    path = Path(value).expanduser()
    if path.is_absolute():
        return path
    base = context.get("base_dir") if isinstance(context, dict) else None
    return (Path(base) if base is not None else Path.cwd()) / path
