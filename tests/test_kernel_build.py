"""The kernels' build switch (safety_core/compiled.py): its values, its record, what it changes
in a compiled kernel, and that numba's on-disk cache never hands one build the other's code.

The switch is read when safety_core.compiled is imported, so every build is a subprocess: a
probe module (a tiny ``@kernel`` computing ``a * b + c``) run with the switch set one way or the
other, against a cache directory of the test's own.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from safety_core.compiled import (
    FP_CONTRACT_VARIABLE,
    KernelBuild,
    build_from_environment,
)
from safety_core.validation import ConfigError

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "fault_scenarios.cli"]

PROBE = """
import json
import sys

from fault_scenarios.cli.kernel_cache import _cached
from safety_core.compiled import KERNEL_BUILD, kernel


@kernel
def mul_add(a, b, c):
    return a * b + c


triples = [[float.fromhex(x) for x in triple] for triple in json.load(sys.stdin)]
cached_before = _cached(mul_add)
results = [mul_add(*triple).hex() for triple in triples]
print(json.dumps({
    "build": KERNEL_BUILD.as_dict(),
    "cached_before": cached_before,
    "cache_hits": sum(mul_add.stats.cache_hits.values()),
    "results": results,
}))
"""

UNKEYED_PROBE = """
import os

from numba import njit

FASTMATH = {"contract"} if os.environ["FP_CONTRACT"] == "1" else False


@njit(cache=True, error_model="numpy", fastmath=FASTMATH)
def mul_add(a, b, c):
    return a * b + c


print(mul_add(1.0 + 2.0**-30, 1.0 - 2.0**-30, -1.0).hex())
"""

TIE = (1.0 + 2.0**-30, 1.0 - 2.0**-30, -1.0)
"""a * b = 1 - 2**-60 exactly, which rounds to 1.0: a * b + c is 0 rounded twice, -2**-60 fused."""


def _triples() -> list[tuple[float, float, float]]:
    """TIE, random products cancelled by their own rounded value (c = -(a * b): twice rounded
    0, fused the product's rounding error) and random sums."""
    rng = np.random.default_rng(21)
    a = rng.normal(size=200) * 10.0 ** rng.integers(-6, 6, size=200)
    b = rng.normal(size=200) * 10.0 ** rng.integers(-6, 6, size=200)
    cancelled = [(x, y, -(x * y)) for x, y in zip(a[:100].tolist(), b[:100].tolist(), strict=True)]
    c = rng.normal(size=100).tolist()
    summed = list(zip(a[100:].tolist(), b[100:].tolist(), c, strict=True))
    return [TIE, *cancelled, *summed]


def _twice_rounded(a: float, b: float, c: float) -> float:
    return a * b + c  # Python floats: IEEE double, each operation rounded


def _fused(a: float, b: float, c: float) -> float:
    return float(Fraction(a) * Fraction(b) + Fraction(c))  # the exact value, rounded once


def _host_has_fma() -> bool:
    import llvmlite.binding as llvm

    return "+fma" in llvm.get_host_cpu_features().flatten().split(",")


def _environment(cache: Path, switch: str | None) -> dict[str, str]:
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    environment.pop(FP_CONTRACT_VARIABLE, None)
    if switch is not None:
        environment[FP_CONTRACT_VARIABLE] = switch
    return environment


def _probe(
    directory: Path, cache: Path, switch: str | None, triples: list[tuple[float, float, float]]
) -> dict:
    script = directory / "probe.py"
    if not script.exists():
        script.write_text(PROBE, encoding="utf-8")
    done = subprocess.run(
        [sys.executable, str(script)],
        input=json.dumps([[x.hex() for x in triple] for triple in triples]),
        capture_output=True,
        text=True,
        env=_environment(cache, switch),
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout)
    report["results"] = [float.fromhex(x) for x in report["results"]]
    return report


@pytest.mark.parametrize(
    ("value", "contract"), [(None, False), ("", False), ("0", False), ("1", True)]
)
def test_the_switch_is_off_unset_empty_or_0_and_on_at_1(value: str | None, contract: bool) -> None:
    environment = {} if value is None else {FP_CONTRACT_VARIABLE: value}
    assert build_from_environment(environment) == KernelBuild(fp_contract=contract)


def test_the_default_build_keeps_the_old_options_and_contraction_adds_only_contract() -> None:
    default, contract = KernelBuild(fp_contract=False), KernelBuild(fp_contract=True)
    assert default.njit_options() == {"cache": True, "error_model": "numpy"}
    assert contract.njit_options() == {**default.njit_options(), "fastmath": {"contract"}}


@pytest.mark.parametrize("value", ["yes", "true", "on", "2", " 1", "1 ", "contract"])
def test_a_bad_switch_value_is_one_line_naming_the_variable_and_the_allowed_values(
    value: str,
) -> None:
    with pytest.raises(ConfigError) as raised:
        build_from_environment({FP_CONTRACT_VARIABLE: value})
    message = str(raised.value)
    assert "\n" not in message
    assert message.startswith(f"environment: {FP_CONTRACT_VARIABLE}: must be 0 ")
    assert "or 1 " in message and message.endswith(f"got {value!r}")


def test_the_build_record_is_json_data_naming_the_build_and_numbas_options() -> None:
    default = KernelBuild(fp_contract=False).as_dict()
    contract = KernelBuild(fp_contract=True).as_dict()
    assert (
        json.loads(json.dumps(default))
        == default
        == {
            "build": "default",
            "switch": {FP_CONTRACT_VARIABLE: "0"},
            "cache": True,
            "error_model": "numpy",
            "fastmath": [],
        }
    )
    assert contract == {
        **default,
        "build": "fp-contract",
        "switch": {FP_CONTRACT_VARIABLE: "1"},
        "fastmath": ["contract"],
    }


def test_the_command_line_reports_a_bad_switch_as_one_line_and_exit_2(tmp_path: Path) -> None:
    arguments = ["run", "paper-pivot-v1", "--runs", "1", "--out", str(tmp_path / "run")]
    done = subprocess.run(
        [*CLI, *arguments],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=_environment(tmp_path / "cache", "yes"),
        timeout=300,
    )
    assert done.returncode == 2, done.stderr[-3000:]
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr[-3000:]
    assert lines[0].startswith(f"rcm-bench run: error: environment: {FP_CONTRACT_VARIABLE}: ")
    assert "must be 0" in lines[0] and "got 'yes'" in lines[0]


EVERY_KERNEL = """
import json
from fault_scenarios.cli.kernel_cache import _our_kernels
kernels = _our_kernels()
print(json.dumps({
    label: [sorted(k.targetoptions.get("fastmath") or ()), k.targetoptions.get("error_model"),
            type(k._cache).__name__]
    for label, k in kernels.items()
}))
"""


@pytest.mark.parametrize(
    ("switch", "fastmath", "cache"),
    [("0", [], "_KernelCache"), ("1", ["contract"], "_KernelCache")],
)
def test_the_switch_reaches_every_kernel_the_compile_notice_finds(
    tmp_path: Path, switch: str, fastmath: list[str], cache: str
) -> None:
    done = subprocess.run(
        [sys.executable, "-c", EVERY_KERNEL],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=_environment(tmp_path / "cache", switch),
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    kernels = json.loads(done.stdout)
    assert len(kernels) >= 49
    assert kernels == {label: [fastmath, "numpy", cache] for label in kernels}


def test_no_kernel_is_declared_with_numba_directly() -> None:
    """Every kernel goes through @kernel: one declared with njit itself would miss the switch."""
    direct = [
        f"{path.relative_to(ROOT)}:{number}"
        for package in ("safety_core", "plant_models")
        for path in sorted((ROOT / package).glob("*.py"))
        if path.name != "compiled.py"
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if "njit" in line or line.startswith(("from numba", "import numba"))
    ]
    assert direct == []


def test_contraction_changes_a_multiply_add_only_when_the_switch_is_on(tmp_path: Path) -> None:
    """Off: every a * b + c is rounded twice, exactly as Python computes it. On, on a CPU with
    FMA: every one is rounded once (the exact value's nearest double), so the cancelled products
    give their rounding error instead of 0, and TIE differs between the builds."""
    triples = _triples()
    default = _probe(tmp_path, tmp_path / "cache-default", "0", triples)
    assert default["build"]["build"] == "default"
    assert default["results"] == [_twice_rounded(*t) for t in triples]
    if not _host_has_fma():
        pytest.skip("this CPU has no FMA: contraction has nothing to fuse")
    contract = _probe(tmp_path, tmp_path / "cache-contract", "1", triples)
    assert contract["build"]["build"] == "fp-contract"
    assert contract["results"] == [_fused(*t) for t in triples]
    assert contract["results"][0] == -(2.0**-60) != default["results"][0] == 0.0
    moved = sum(a != b for a, b in zip(default["results"], contract["results"], strict=True))
    assert moved > len(triples) // 4


def test_one_cache_directory_never_hands_one_build_the_others_machine_code(
    tmp_path: Path,
) -> None:
    """Both builds against one NUMBA_CACHE_DIR, alternately: each compiles on its first run
    even though the other's entry is there (and the compile notice's check says so), loads its
    own on its second, and computes its own result every time; the directory holds one index
    per build."""
    if not _host_has_fma():
        pytest.skip("this CPU has no FMA: the two builds' machine code computes the same")
    cache = tmp_path / "cache"
    runs = [_probe(tmp_path, cache, switch, [TIE]) for switch in ("0", "1", "0", "1")]
    assert [run["results"][0] for run in runs] == [0.0, -(2.0**-60), 0.0, -(2.0**-60)]
    assert [run["cached_before"] for run in runs] == [False, False, True, True]
    assert [run["cache_hits"] for run in runs] == [0, 0, 1, 1]
    indexes = sorted(re.sub(r"-\d+\.py\d+\.nbi$", "", p.name) for p in cache.rglob("*.nbi"))
    assert indexes == ["probe.mul_add", "probe.mul_add.fp-contract"]


def test_numba_alone_keys_its_cache_on_neither_build_which_is_why_the_build_names_its_own(
    tmp_path: Path,
) -> None:
    """The premise of the separate cache files: with plain ``njit(cache=True, fastmath=...)``
    the second build run against a shared cache loads the first one's machine code (numba's
    index key is the signature, the CPU and the bytecode). If this fails, numba keys on the
    fast-math flags now and the fp-contract file names in safety_core/compiled.py may be dropped."""
    if not _host_has_fma():
        pytest.skip("this CPU has no FMA: the two builds' machine code computes the same")
    script = tmp_path / "unkeyed.py"
    script.write_text(UNKEYED_PROBE, encoding="utf-8")

    def run(switch: str) -> float:
        environment = {**_environment(tmp_path / "cache", None), "FP_CONTRACT": switch}
        done = subprocess.run(
            [sys.executable, str(script)],
            capture_output=True,
            text=True,
            env=environment,
            timeout=300,
        )
        assert done.returncode == 0, done.stderr[-3000:]
        return float.fromhex(done.stdout.strip())

    assert [run("0"), run("1")] == [0.0, 0.0]  # the contraction build ran the default's code


STAMP = """
import json
from safety_core.compiled import kernel_sources_digest
from safety_core.motion_consistency import consistency_update_kernel
from safety_core.loop_measurements import measure_loop_kernel
stamps = [k._cache._impl.locator.get_source_stamp() for k in (consistency_update_kernel,
          measure_loop_kernel)]
print(json.dumps({"digest": kernel_sources_digest(), "carried": [s[1] for s in stamps]}))
"""


def test_a_callee_changed_in_another_module_stales_every_kernel_that_inlines_it(
    tmp_path: Path,
) -> None:
    """numba stamps a cached kernel with its own source file only, and compiles its callees into
    it: with the motion-consistency kernel edited, the loop kernel that calls it loaded the old
    rule from __pycache__ (seen while changing it). Every kernel's stamp carries a digest of
    every kernel module: an edit to any of them changes every stamp; an edit to a module
    without kernels (the supervisor) changes none."""
    import shutil

    for package in ("safety_core", "plant_models"):
        shutil.copytree(
            ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__")
        )

    def stamp() -> dict:
        done = subprocess.run(
            [sys.executable, "-c", STAMP],
            capture_output=True,
            text=True,
            cwd=tmp_path,
            env={**_environment(tmp_path / "cache", "0"), "PYTHONPATH": str(tmp_path)},
            timeout=300,
        )
        assert done.returncode == 0, done.stderr[-3000:]
        return json.loads(done.stdout)

    before = stamp()
    assert before["carried"] == [before["digest"]] * 2
    supervisor = tmp_path / "safety_core" / "supervisor.py"
    supervisor.write_text(supervisor.read_text(encoding="utf-8") + "\n# no kernel here\n")
    assert stamp() == before
    callee = tmp_path / "safety_core" / "motion_consistency.py"
    callee.write_text(callee.read_text(encoding="utf-8") + "\n# a kernel module edited\n")
    after = stamp()
    assert after["digest"] != before["digest"] and after["carried"] == [after["digest"]] * 2
