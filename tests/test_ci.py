"""CI runs what users run (issue #23): under ``make ci`` a slow test that skips fails the run, with its reason."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import STRICT_SLOW_ENV

ROOT = Path(__file__).resolve().parents[1]

_TESTS = """
import pytest

@pytest.mark.slow
def test_slow_needs_a_browser():
    pytest.skip("no Chromium installed")

def test_fast_may_skip():
    pytest.skip("tensorboard is not installed")

@pytest.mark.slow
@pytest.mark.skipif(True, reason="Debian package invesalius-examples is not installed")
def test_slow_skipif():
    pass

@pytest.mark.slow
def test_slow_runs():
    assert 1 + 1 == 2
"""


def _run(tmp_path, strict: bool) -> subprocess.CompletedProcess:
    (tmp_path / "conftest.py").write_text("from tests.conftest import pytest_runtest_makereport  # noqa: F401\n")
    (tmp_path / "test_sample.py").write_text(_TESTS)
    env = {k: v for k, v in os.environ.items() if k != STRICT_SLOW_ENV}
    env["PYTHONPATH"] = str(ROOT)
    if strict:
        env[STRICT_SLOW_ENV] = "1"
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rA", str(tmp_path),
                           "--rootdir", str(tmp_path), "-o", "markers=slow"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)  # fmt: skip


def test_slow_skips_fail_only_in_strict_mode(tmp_path):
    relaxed = _run(tmp_path, strict=False)
    assert relaxed.returncode == 0 and "1 passed, 3 skipped" in relaxed.stdout, relaxed.stdout[-1500:]
    strict = _run(tmp_path, strict=True)
    out = strict.stdout
    assert strict.returncode == 1, out[-1500:]
    assert "no Chromium installed" in out and "invesalius-examples is not installed" in out
    assert "1 failed, 1 passed, 1 skipped, 1 error" in out  # the skipif fails in setup: reported as an error


@pytest.mark.slow
def test_a_failing_browser_test_leaves_a_screenshot(tmp_path):
    from .browser import chromium

    shot = tmp_path / "failure.png"
    with pytest.raises(AssertionError, match="on purpose"), chromium(screenshot_on_failure=shot) as drv:
        drv.get("data:text/html,<h1>lfnet</h1>")
        raise AssertionError("on purpose")
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
