"""The HTML report in a real browser: headless Chromium (Debian's package; .ci/run installs it
where missing) loads it with no console message, its plots are in the page, and a screenshot
of it is not blank. Outside CI the test is skipped when Chromium is not installed."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fault_scenarios.cli import main

FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--enable-logging=stderr",
    "--v=0",
)


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    if os.environ.get("CI"):
        pytest.fail("Chromium is missing: .ci/run installs Debian's chromium package")
    pytest.skip("Chromium is not installed (apt-get install chromium)")


def _open(page: Path, profile: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [_chromium(), *FLAGS, f"--user-data-dir={profile}", *extra, page.as_uri()],
        capture_output=True,
        text=True,
        timeout=120,
    )


def _console(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if ":CONSOLE" in line]


def test_the_console_check_sees_a_page_with_errors(tmp_path: Path) -> None:
    broken = tmp_path / "broken.html"
    broken.write_text("<!DOCTYPE html><html><body><script>missing();</script></body></html>")
    assert _console(_open(broken, tmp_path / "profile", "--dump-dom").stderr)


def test_the_html_report_loads_cleanly_renders_its_plots_and_is_not_blank(
    tmp_path: Path,
) -> None:
    campaign = tmp_path / "campaign"
    assert main(
        [
            "run",
            "paper-pivot-v1",
            "motor-stall-v1",
            "--runs",
            "2",
            "--out",
            str(campaign),
            "--quiet",
            "--set",
            "method=reference",
        ]
    ) in (0, 1)
    assert main(["report", str(campaign), "--format", "html"]) == 0
    page = campaign / "report.html"
    text = page.read_text(encoding="utf-8")
    assert "<script" not in text
    assert not re.search(r"""(src|href)\s*=\s*["'](https?:)?//""", text), "fetches nothing"

    loaded = _open(page, tmp_path / "profile", "--dump-dom")
    assert loaded.returncode == 0, loaded.stderr[-2000:]
    assert not _console(loaded.stderr), _console(loaded.stderr)
    dom = loaded.stdout
    assert dom.count("<svg") >= 2, "the box plots and the worst run's timeline"
    assert dom.count("<path") > 50, "the plots have content"
    assert "Requirements traceability" in dom and "FAIL" in dom

    screenshot = tmp_path / "report.png"
    shot = _open(
        page, tmp_path / "profile2", "--window-size=1280,1600", f"--screenshot={screenshot}"
    )
    assert shot.returncode == 0 and screenshot.exists(), shot.stderr[-2000:]
    from matplotlib.image import imread

    pixels = imread(screenshot)[..., :3]
    not_white = np.any(pixels < 0.95, axis=-1).mean()
    colours = len(np.unique((pixels * 255).astype(np.uint8).reshape(-1, 3), axis=0))
    assert not_white > 0.05, f"the page is nearly blank ({not_white:.1%} non-white)"
    assert colours > 50, f"only {colours} colours: no plots drawn"
