"""Shared fixtures: devices, tiny volumes and cameras. Tests make their own data; nothing is downloaded."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch
import torch.nn.functional as F

import lfnet  # noqa: F401  (imported first by tests/__init__.py: passive OpenMP waiting, before torch loads)
from lfnet.camera import LightFieldCamera
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

from .eval_fixtures import eval_run, tiny_data, trained_ckpt  # noqa: F401  (session fixtures, defined once)
from .kernel_warmup import lock_numba_cache

# two cores: two threads, or one (torch's and numba's) for each of pytest-xdist's two workers
torch.set_num_threads(1 if os.environ.get("PYTEST_XDIST_WORKER") else 2)
if os.environ.get("PYTEST_XDIST_WORKER"):
    import numba

    numba.set_num_threads(1)

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.fixture(params=DEVICES)
def device(request) -> torch.device:
    return torch.device(request.param)


def smooth_random_volume(shape=(20, 24, 22), seed=0, coarse=6) -> Volume:
    """A smooth random volume in [0, 1] (upsampled noise), so that TF peaks make structure."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(1, 1, coarse, coarse, coarse, generator=g, dtype=torch.float64)
    x = F.interpolate(x, size=shape, mode="trilinear", align_corners=True)[0, 0]
    x = (x - x.min()) / (x.max() - x.min())
    return Volume(x.float(), name=f"random_{seed}")


def blob_volume(shape=(32, 32, 32), radius=0.25) -> Volume:
    """A soft ball in the middle of an empty box: most bricks are empty."""
    zz, yy, xx = np.meshgrid(*[np.linspace(-0.5, 0.5, n) for n in shape], indexing="ij")
    r = np.sqrt(xx**2 + yy**2 + zz**2)
    data = np.clip((radius - r) / 0.1 + 0.5, 0, 1).astype(np.float32)
    return Volume(data, name="blob")


@pytest.fixture
def random_volume() -> Volume:
    return smooth_random_volume()


@pytest.fixture
def blob() -> Volume:
    return blob_volume()


@pytest.fixture
def peaked_tf() -> TransferFunction:
    """Control points on multiples of 1/64, so a 4097-entry LUT reproduces the TF exactly at its kinks."""
    return TransferFunction.from_points(
        [0.0, 0.375, 0.5, 0.625, 0.75, 1.0],
        [(0, 0, 0, 0), (1, 0, 0, 0), (1, 0.5, 0, 0.4), (0, 1, 0, 0.05), (0, 0.3, 1, 0.7), (1, 1, 1, 0.9)],
    )


@pytest.fixture
def small_camera() -> LightFieldCamera:
    return LightFieldCamera(
        rows=3,
        cols=3,
        baseline=0.03,
        fov_deg=30.0,
        width=10,
        height=8,
        near=1.2,
        far=3.2,
        eye=(0.1, 0.05, 2.2),
    )


# ------------------------------------------------------------------------------ the numba compile phase
#: a session of at least this many tests compiles every kernel first, in parallel (tests/kernel_warmup.py); a
#: handful of tests compiles only what it uses, as it goes
WARMUP_MIN_TESTS = 50
NO_WARMUP_ENV = "LFNET_NO_WARMUP"
_compile_phase: dict = {}
# every process of the session (pytest-xdist's workers too) may save a kernel to numba's cache at once
lock_numba_cache()


def _xdist_controller(config) -> bool:
    return not hasattr(config, "workerinput") and config.getoption("dist", "no") != "no"


def _warm(config) -> None:
    if config.option.collectonly or os.environ.get(NO_WARMUP_ENV) == "1":
        return
    from .kernel_warmup import warm

    seconds, workers, jobs = warm()
    _compile_phase.update(seconds=seconds, workers=workers, jobs=jobs)
    reporter = config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(f"numba compile phase: {seconds:.1f} s ({len(jobs)} jobs on {workers} processes)")


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session):
    if _xdist_controller(session.config):  # before the workers start: they load every kernel from the cache
        _warm(session.config)


def pytest_collection_finish(session):
    if hasattr(session.config, "workerinput") or _xdist_controller(session.config):
        return
    if len(session.items) >= WARMUP_MIN_TESTS:
        _warm(session.config)


def pytest_terminal_summary(terminalreporter):
    if _compile_phase:
        slowest = max(_compile_phase["jobs"], key=lambda j: j[1])
        terminalreporter.write_line(
            f"numba compile phase: {_compile_phase['seconds']:.1f} s of the session, before the first test "
            f"({len(_compile_phase['jobs'])} jobs on {_compile_phase['workers']} processes; slowest {slowest[0]} "
            f"{slowest[1]:.1f} s); the tests' durations exclude it"
        )


# ------------------------------------------------------------------------------------ CI: no silent skips
#: set by ``make ci`` (what ``.ci/run`` runs): CI installs every dependency the slow tests need (Chromium, the
#: real volumes, the wheel toolchain), so a slow test that skips there hides a broken install step
STRICT_SLOW_ENV = "LFNET_NO_SLOW_SKIPS"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if os.environ.get(STRICT_SLOW_ENV) == "1" and report.skipped and item.get_closest_marker("slow") is not None:
        reason = report.longrepr[-1] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"a slow test skipped where CI should have all it needs ({STRICT_SLOW_ENV}=1): {reason}"
