"""The optional compiled kernels (``flexfollow._native``, built from ``_native.c``
where a C compiler is found at install) and the switch that turns them off.

Every kernel gives the numbers of the Python code it mirrors to the last bit
(docs/vehicle-models.md, "Compiled steps"); the Python code stays the
reference and runs wherever a kernel is missing, off or declines a call.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from types import ModuleType
from typing import Any

__all__ = ["ENABLED", "kernel", "native"]


def _load() -> ModuleType | None:
    """``flexfollow._native``, or None where it was not built (no C compiler at install)."""
    try:
        return importlib.import_module("flexfollow._native")
    except ImportError:
        return None


native: ModuleType | None = _load()
"""The extension module, or None where it was not built."""

ENABLED: bool = native is not None and os.environ.get("FLEXFOLLOW_NATIVE", "1") != "0"
"""Whether the kernels are used by default: built, and ``FLEXFOLLOW_NATIVE`` is
not ``0`` (read once, at import)."""


def kernel(name: str, enabled: bool | None = None) -> Callable[..., Any] | None:
    """The kernel ``name`` of the extension where it is used (``enabled``,
    default :data:`ENABLED`, and built), else None."""
    use = ENABLED if enabled is None else bool(enabled)
    if not use or native is None:
        return None
    fn: Callable[..., Any] = getattr(native, name)
    return fn
