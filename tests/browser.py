"""Headless Debian Chromium through selenium, for the page tests and ``scripts/bench_serve.py``: the system
browser only (nothing downloads a browser build), a fixed window, a throw-away profile."""

from __future__ import annotations

import shutil
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--no-first-run", "--disable-quic")  # fmt: skip


def missing_browser() -> str | None:
    """Why no browser test can run here, or ``None``."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install -e '.[dev]')"
    if not (shutil.which("chromium") or shutil.which("chromium-browser")) or not shutil.which("chromedriver"):
        return "no Chromium/ChromeDriver installed (Debian: apt-get install chromium chromium-driver)"
    return None


def start_chromium(window=(800, 600)):
    """``(driver, profile folder)``; skips the calling test when no browser is installed."""
    reason = missing_browser()
    if reason:
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium") or shutil.which("chromium-browser")
    profile = tempfile.mkdtemp(prefix="lfnet-chromium-")
    for arg in (*FLAGS, f"--user-data-dir={profile}", f"--window-size={window[0]},{window[1]}"):
        opts.add_argument(arg)
    return webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=opts), profile


@contextmanager
def chromium(window=(800, 600), screenshot_on_failure: Path | None = None):
    """A headless Chromium for one ``with`` block; a failure inside it saves a screenshot (when a path is given)."""
    drv, profile = start_chromium(window)
    try:
        yield drv
    except BaseException:
        if screenshot_on_failure is not None:
            try:
                drv.save_screenshot(str(screenshot_on_failure))
            except Exception:  # the browser itself may be what failed
                pass
        raise
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def wait_for(drv, script: str, seconds: float = 60.0, poll: float = 0.02):
    """Poll the page until ``script`` returns something truthy (returned); ``TimeoutError`` after ``seconds``."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        value = drv.execute_script(script)
        if value:
            return value
        time.sleep(poll)
    raise TimeoutError(f"timed out after {seconds:g} s waiting for: {script}")
