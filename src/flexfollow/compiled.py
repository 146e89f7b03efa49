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

__all__ = ["ABI", "ENABLED", "STATUS", "constants", "kernel", "native"]


ABI = 6
"""The kernels' interface this Python code is written for (``ABI_VERSION`` in
``_native.c``): a build of another version (a stale in-place build of an older
checkout, say) is not used."""

OFF_VALUES = frozenset({"0", "false", "off", "no"})
"""Values of ``FLEXFOLLOW_NATIVE`` that turn the kernels off (any case)."""


def _load() -> tuple[ModuleType | None, str]:
    """``flexfollow._native`` and why it is not used where it is not."""
    try:
        module = importlib.import_module("flexfollow._native")
    except ImportError as exc:
        return None, f"not built ({exc})"
    if getattr(module, "ABI", None) != ABI:
        return None, (
            f"built for interface {getattr(module, 'ABI', None)!r}, this code needs {ABI} "
            "(reinstall: pip install -e .)"
        )
    return module, "built"


native, STATUS = _load()
"""The extension module (None where it is missing or of another interface), and
a sentence saying which (``STATUS``)."""

_SWITCH = os.environ.get("FLEXFOLLOW_NATIVE", "1").strip().lower()
ENABLED: bool = native is not None and _SWITCH not in OFF_VALUES
"""Whether the kernels are used by default: built, and ``FLEXFOLLOW_NATIVE`` is
not one of :data:`OFF_VALUES` (read once, at import)."""


def kernel(name: str, enabled: bool | None = None) -> Callable[..., Any] | None:
    """The kernel ``name`` of the extension where it is used (``enabled``,
    default :data:`ENABLED`, and built), else None."""
    use = ENABLED if enabled is None else bool(enabled)
    if not use or native is None:
        return None
    fn: Callable[..., Any] = getattr(native, name)
    return fn


def constants(name: str) -> int:
    """How many constants the kernel ``name`` reads (the build's own count)."""
    if native is None:
        raise RuntimeError(f"flexfollow._native is {STATUS}")
    count: int = native.CONSTANTS[name]
    return count
