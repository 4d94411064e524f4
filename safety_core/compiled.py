"""How every numba kernel of safety_core and plant_models is compiled: the one definition of the
compile options (``@kernel``), the one build switch that changes them, and the build as data.

Every kernel is declared ``@kernel`` (``from safety_core.compiled import kernel``), which is
``numba.njit(cache=True, error_model="numpy")``: machine code for the host CPU, cached on disk
(``__pycache__``, or ``NUMBA_CACHE_DIR``), division by zero giving inf/NaN as numpy does.

The build switch, read once from the environment when this module is imported:

* ``RCM_BENCH_KERNEL_FP_CONTRACT`` unset, empty or ``0``: the default build, as above.
* ``RCM_BENCH_KERNEL_FP_CONTRACT=1``: every kernel is compiled with ``fastmath={"contract"}``,
  LLVM's ``contract`` flag and no other fast-math flag: ``a * b + c`` may become one fused
  multiply-add (rounded once instead of twice) where the CPU has FMA; nothing else is relaxed
  (no reassociation, NaN and infinity and signed zeros kept). Without the flag LLVM never fuses
  a multiply and an add, whatever the CPU (here ``NUMBA_CPU_NAME=generic`` gives the same bits
  as the host's FMA-capable build); contraction is what another compiler or build may do, and
  ``benchmarks/cross_build.py`` measures how far it moves a campaign's results.

Any other value is a :class:`~safety_core.validation.ConfigError` at import (one line naming the
variable and the allowed values; the command line makes it exit code 2).

numba's cache does not tell the two builds apart: its index is keyed on the signature, the CPU
and the function's bytecode, not on the fast-math flags, so a build with contraction would load
the default build's machine code from a shared cache (and the reverse). The contraction build
therefore keeps its own cache files beside the default ones (``name.fp-contract-LINE.pyXY.nbi``
instead of ``name-LINE.pyXY.nbi``), so neither build can be handed the other's code in any cache
directory; ``tests/test_kernel_build.py`` holds that against numba. Nor does numba's cache see a
callee change in another module (it stamps a kernel with its own file): every kernel's stamp
also carries :func:`kernel_sources_digest`, so that no kernel runs a callee's old code.

``KERNEL_BUILD`` is the build in effect; ``KERNEL_BUILD.as_dict()`` is the JSON-ready record of
it (the build's name, the switch's value and numba's options) for a campaign's platform record.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Final, TypeVar, cast

from numba import njit
from numba.core.caching import (
    CompileResultCacheImpl,
    FunctionCache,
    InTreeCacheLocator,
    UserProvidedCacheLocator,
    UserWideCacheLocator,
)

from safety_core.validation import ConfigError

FP_CONTRACT_VARIABLE: Final = "RCM_BENCH_KERNEL_FP_CONTRACT"
"""The environment variable of the build switch."""
_SWITCH_VALUES: Final = {"": False, "0": False, "1": True}
_CONTRACT_TAG: Final = "fp-contract"

F = TypeVar("F", bound=Callable[..., Any])


@dataclass(frozen=True, slots=True)
class KernelBuild:
    """One build of the kernels: numba's options for every kernel follow from it."""

    fp_contract: bool
    """Floating-point contraction (fused multiply-add) allowed: ``fastmath={"contract"}``."""

    @property
    def name(self) -> str:
        return _CONTRACT_TAG if self.fp_contract else "default"

    @property
    def fastmath(self) -> frozenset[str]:
        return frozenset({"contract"}) if self.fp_contract else frozenset()

    def njit_options(self) -> dict[str, Any]:
        """The keyword arguments every kernel's ``numba.njit`` gets in this build."""
        options: dict[str, Any] = {"cache": True, "error_model": "numpy"}
        if self.fastmath:
            options["fastmath"] = set(self.fastmath)
        return options

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: ``{"build", "switch", "cache", "error_model", "fastmath"}``."""
        options = self.njit_options()
        return {
            "build": self.name,
            "switch": {FP_CONTRACT_VARIABLE: "1" if self.fp_contract else "0"},
            "cache": options["cache"],
            "error_model": options["error_model"],
            "fastmath": sorted(self.fastmath),
        }


def build_from_environment(environment: Mapping[str, str] | None = None) -> KernelBuild:
    """The build ``environment`` (default ``os.environ``) asks for; a bad switch value is a
    ConfigError naming the variable and its allowed values."""
    environment = os.environ if environment is None else environment
    value = environment.get(FP_CONTRACT_VARIABLE, "")
    if value not in _SWITCH_VALUES:
        raise ConfigError(
            FP_CONTRACT_VARIABLE,
            "must be 0 (the default build) or 1 (kernels compiled with fastmath={'contract'}: "
            f"fused multiply-add where the CPU has it), got {value!r}",
            "environment",
        )
    return KernelBuild(fp_contract=_SWITCH_VALUES[value])


KERNEL_BUILD: Final = build_from_environment()
"""The build of this process's kernels (the switch is read once, here)."""
_NJIT_OPTIONS: Final = KERNEL_BUILD.njit_options()


_KERNEL_PACKAGES: Final = ("safety_core", "plant_models")
"""The packages whose modules hold kernels (and only they: a kernel calls kernels alone)."""


@functools.cache
def kernel_sources_digest() -> str:
    """A digest of every module of :data:`_KERNEL_PACKAGES` that declares a kernel. numba stamps
    a cached kernel with its own file alone, but compiles its callees into it, so a kernel
    whose callee changed in another module would load machine code of the callee's old source
    (seen here: the motion-consistency kernel edited, the loop kernel that calls it ran the
    old rule from ``__pycache__``). Every kernel's stamp carries this digest too: changing
    any kernel's module recompiles them all, changing other code recompiles none."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent
    for package in _KERNEL_PACKAGES:
        for path in sorted((root / package).glob("*.py")):
            text = path.read_bytes()
            if b"@kernel" in text:
                digest.update(path.name.encode() + b"\0" + text)
    return digest.hexdigest()


class _KernelSourcesStamp:
    """A numba cache locator whose source stamp is its file's and every kernel module's."""

    def get_source_stamp(self) -> Any:
        return (super().get_source_stamp(), kernel_sources_digest())  # type: ignore[misc]


class _InTreeLocator(_KernelSourcesStamp, InTreeCacheLocator):
    pass


class _UserProvidedLocator(_KernelSourcesStamp, UserProvidedCacheLocator):
    pass


class _UserWideLocator(_KernelSourcesStamp, UserWideCacheLocator):
    pass


class _KernelCacheImpl(CompileResultCacheImpl):
    """numba's cache of one kernel, stamped with every kernel module's source; named apart for
    the contraction build."""

    # numba's own order: NUMBA_CACHE_DIR, then __pycache__ beside the source, then the user's.
    _locator_classes: ClassVar[list[type]] = [
        _UserProvidedLocator,
        _InTreeLocator,
        _UserWideLocator,
    ]

    def get_filename_base(self, fullname: str, abiflags: str) -> str:
        if KERNEL_BUILD.fp_contract:
            fullname = f"{fullname}.{_CONTRACT_TAG}"
        return super().get_filename_base(fullname, abiflags)


class _KernelCache(FunctionCache):
    _impl_class = _KernelCacheImpl


def kernel(function: F) -> F:
    """Compile ``function`` as a kernel of this build (``numba.njit`` with the build's options,
    cached in the build's own cache files, stamped with every kernel module's source)."""
    dispatcher = njit(**_NJIT_OPTIONS)(function)
    if type(dispatcher._cache) is not FunctionCache:  # pragma: no cover - a numba change
        raise RuntimeError(
            f"numba's dispatcher cache is {type(dispatcher._cache).__name__}, not "
            "FunctionCache: the kernels cannot keep their own cache stamps"
        )
    dispatcher._cache = _KernelCache(dispatcher.py_func)
    return cast(F, dispatcher)
