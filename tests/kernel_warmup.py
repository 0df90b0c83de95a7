"""The numba compile phase of a test session: every kernel specialisation the suite uses, compiled once, up front,
on every core (issue #32: a fresh clone has no numba cache, and compiling is most of a cold ``make test``).

Each job below calls lfnet's own code on a tiny scene, so it compiles exactly the specialisations (argument types,
``None`` for a mode that is off) the tests and users get: ``march_numba`` once per combination of its optional
arrays, and the synthesis kernels (warp, layer warps, reliability, gather, threshold selection, blend) through
``synthesise`` with the torch marcher for the reference, so that those jobs do not compile the marcher again.
Jobs run in a pool of spawned processes (one per core) and write numba's on-disk cache (``cache=True``); the test
processes (``make test``'s two pytest-xdist workers, or pytest alone), which then compile nothing themselves, load
each kernel from that cache on first use. Two processes may compile two specialisations of one kernel at once:
numba's cache index is read, extended and written back, so every process of the session holds a file lock around
each cache read and write (:func:`lock_numba_cache`).

``tests/conftest.py`` runs :func:`warm` before the first test (with xdist: before the workers start; without: in a
session of many tests) and prints the phase's time ("numba compile phase: N s"); ``LFNET_NO_WARMUP=1`` turns it
off. With a warm cache the phase is the pool's start-up and a few tiny renders (a few seconds).
"""

from __future__ import annotations

import multiprocessing
import os
import tempfile
import time

#: the march kernel's specialisations the suite uses: (pre-integrated, shaded, jittered, layers[, compact]), each
#: ``None`` or an array in the kernel's arguments (compact: the volume is uint16 levels, not float32; shading without
#: pre-integration passes no centroid table; a ray subset is a run-time flag, the same specialisation as the full
#: render)
MARCH_MODES = [
    *[(True, shaded, jittered, layered) for shaded in (True, False) for jittered, layered in [(0, 0), (1, 0), (0, 1)]],
    *[(False, False, jittered, layered) for jittered, layered in [(0, 0), (1, 0), (0, 1)]],
    # a compact volume (uint16 levels, issue #31): pre-integrated, lit and unlit (tests/test_volume_store.py)
    *[(True, shaded, 0, 0, 1) for shaded in (True, False)],
]

_LOCK = os.path.join(tempfile.gettempdir(), f"lfnet-numba-cache-{os.getuid() if hasattr(os, 'getuid') else 0}.lock")


def lock_numba_cache() -> None:
    """Serialise numba's cache-index updates between processes (its read-modify-write is not atomic)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: warm() runs a single worker then
        return
    from numba.core.caching import IndexDataCacheFile

    if getattr(IndexDataCacheFile.save, "lfnet_locked", False):
        return

    def locked(fn):
        def wrapper(self, *args, **kwargs):
            with open(_LOCK, "a+") as fh:
                fcntl.flock(fh, fcntl.LOCK_EX)
                try:
                    return fn(self, *args, **kwargs)
                finally:
                    fcntl.flock(fh, fcntl.LOCK_UN)

        wrapper.lfnet_locked = True
        return wrapper

    IndexDataCacheFile.save = locked(IndexDataCacheFile.save)
    IndexDataCacheFile.load = locked(IndexDataCacheFile.load)


def _init_worker() -> None:
    import torch

    torch.set_num_threads(1)
    lock_numba_cache()


def _scene():
    import numpy as np

    from lfnet.camera import LightFieldCamera
    from lfnet.transfer import TransferFunction
    from lfnet.volume import Volume

    z, y, x = np.meshgrid(*[np.linspace(-0.5, 0.5, 12)] * 3, indexing="ij")
    data = np.clip(0.5 - np.sqrt(x**2 + y**2 + z**2) / 0.6, 0, 1).astype(np.float32)
    vol = Volume(data, name="warmup")
    tf = TransferFunction.from_points(
        [0.0, 0.3, 0.6, 1.0], [(0, 0, 0, 0), (1, 0, 0, 0.3), (0, 1, 0, 0.6), (1, 1, 1, 0.9)]
    )
    cam = LightFieldCamera(rows=3, cols=3, baseline=0.03, fov_deg=30.0, width=8, height=6, near=1.2, far=3.2,
                           eye=(0.1, 0.05, 2.2))  # fmt: skip
    return vol, tf, cam


def march(mode: tuple) -> None:
    """One specialisation of the march kernel (a ray subset of it: the full render is the same one)."""
    from lfnet.io.store import build_store
    from lfnet.render.numba_marcher import march_numba
    from lfnet.render.prepare import prepare
    from lfnet.render.settings import RenderSettings, Shading
    from lfnet.volume import Volume

    preintegrated, shaded, jittered, layered, compact = map(bool, (*mode, 0)[:5])
    vol, tf, cam = _scene()
    if compact:
        vol = Volume.from_store(build_store(vol.numpy(), 0.0, 1.0), name="warmup")
    s = RenderSettings(preintegrated=preintegrated, shading=Shading() if shaded else None, jitter=jittered)
    layers = (2, 0.01, 0.99, 1e-3) if layered else None
    march_numba(prepare(vol, tf, s), cam, list(range(cam.n_views)), s, layers=layers)


def synthesis() -> None:
    """The synthesis kernels, through ``synthesise`` (the reference cast by the torch marcher)."""
    import torch

    from lfnet.render.layers import LayerSettings
    from lfnet.synthesis.pipeline import synthesise
    from lfnet.synthesis.reliability import ReliabilitySettings

    vol, tf, cam = _scene()
    common = {"render_backend": "torch", "split_timing": False}
    synthesise(vol, tf, cam, recast=0.3, **common)  # warp, reliability (gather), threshold selection
    synthesise(vol, tf, cam, refine_steps=2, recast=0.3, reliability=ReliabilitySettings(method="splat"), **common)
    synthesise(vol, tf, cam, layers=2, recast=0.3, **common)  # the splat layer warp
    synthesise(vol, tf, cam, layers=2, layering=LayerSettings(warp="backward"), **common)
    synthesise(vol, tf, cam, references=2, recast=0.3, **common)  # the blend of several references

    from lfnet.serve.encode import quilt_u8

    quilt_u8(torch.zeros(4, 3, 2, 2), (2, 2))


def _label(job) -> str:
    if job == "synthesis":
        return "the synthesis kernels"
    modes = [name for name, on in zip(("pre-integrated", "shaded", "jittered", "layers"), job) if on]
    return f"march ({', '.join(modes) or 'point sampling'})"


def _run(job) -> tuple[str, float]:
    t0 = time.perf_counter()
    if job == "synthesis":
        synthesis()
    else:
        march(job)
    return _label(job), time.perf_counter() - t0


def warm(workers: int | None = None) -> tuple[float, int, list[tuple[str, float]]]:
    """Compile every job's kernels into numba's cache; returns (wall seconds, workers, [(job, seconds)])."""
    try:
        import fcntl  # noqa: F401
    except ImportError:  # pragma: no cover
        workers = 1
    workers = workers or max(1, min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1, 8))
    # the longest first (layers, then the synthesis kernels, then shading), so that the workers end together
    jobs = [*[m for m in MARCH_MODES if m[3]], "synthesis", *[m for m in MARCH_MODES if not m[3]]]
    t0 = time.perf_counter()
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(workers, initializer=_init_worker) as pool:
        done = list(pool.imap_unordered(_run, jobs, chunksize=1))
    return time.perf_counter() - t0, workers, done
