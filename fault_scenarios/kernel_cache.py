"""Whether the compiled numerical kernels are in numba's on-disk cache, and the one-line notice
a command prints before the first run compiles them.

The kernels (``@njit(cache=True)`` in safety_core and plant_models) compile on their first call
after an install or a change of their source, about half a second each on this machine, and are
loaded from ``__pycache__`` afterwards. Without a notice the first campaign is silent for that
long. Whether a kernel is cached is read from numba's own index file, which also records the
source it was compiled from, so an edited kernel counts as uncompiled.
"""

from __future__ import annotations

import logging
import sys

LOGGER = logging.getLogger(__name__)
OUR_PACKAGES = ("safety_core.", "plant_models.", "fault_scenarios.")
SECONDS_PER_KERNEL = 0.45
"""Measured: 13 kernels compiled in 6.0 s on this machine (2 cores; the first run after a clone
7.8 s, the next 1.8 s)."""


def uncompiled_kernels() -> list[str]:
    """The cached kernels of every loaded module of ours that have no usable cache entry."""
    try:
        from numba.core.registry import CPUDispatcher
    except ImportError:  # pragma: no cover - numba is a dependency
        return []
    pending = []
    for name, module in list(sys.modules.items()):
        if module is None or not name.startswith(OUR_PACKAGES):
            continue
        for attribute, value in list(vars(module).items()):
            if not isinstance(value, CPUDispatcher) or value.py_func.__module__ != name:
                continue
            if not _cached(value):
                pending.append(f"{name}.{attribute}")
    return sorted(pending)


def _cached(dispatcher: object) -> bool:
    cache = getattr(dispatcher, "_cache", None)
    index_file = getattr(cache, "_cache_file", None)
    if index_file is None:  # no cache=True: compiled every time, nothing to announce
        return True
    try:
        return bool(index_file._load_index())  # numba's index: {} when absent or stale
    except Exception:  # an unreadable index is recompiled by numba as well
        LOGGER.debug("kernel cache index of %s unreadable", dispatcher, exc_info=True)
        return False


def compile_notice(kernels: list[str]) -> str | None:
    """The notice for ``kernels`` still to compile, or None when there are none."""
    if not kernels:
        return None
    seconds = max(1, round(len(kernels) * SECONDS_PER_KERNEL))
    return (
        f"rcm-bench: compiling {len(kernels)} numerical kernels for first use (about {seconds} s, "
        "once after an install or a change; cached afterwards)"
    )
