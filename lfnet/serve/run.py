"""``lfnet-serve`` as a plain function: build the scene from the config, warm the kernels, serve on uvicorn.

The address line ``http://HOST:PORT/`` is printed on stdout, on a line of its own, once the server accepts
connections (``port=0`` binds a free port first, so the line names the real one).
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Mapping

from lfnet.config.scene import (
    build_camera,
    build_layering,
    build_reliability,
    build_settings,
    build_tf,
    build_volume,
    describe_volume,
)
from lfnet.synthesis.recast import parse_recast

from .protocol import SETTINGS, ProtocolError, Settings, parse_settings
from .scene import LiveScene

__all__ = ["LOOPBACK", "build_scene", "check_host", "launch", "pyramid_source", "serve"]

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def check_host(host: str) -> str | None:
    """A warning for a non-loopback bind address, else ``None``."""
    if host in LOOPBACK or host.startswith("127."):
        return None
    return (f"warning: lfnet-serve binds {host}: anyone who can reach this address can drive the server "
            f"(it has no authentication); the default is host=127.0.0.1")  # fmt: skip


def _initial_settings(cfg: Mapping) -> Settings:
    keys = {k: cfg[k] for k in SETTINGS if k in cfg}
    if "recast" in keys:
        parse_recast(keys["recast"])  # the synthesis's own message for a bad value
        keys["recast"] = keys["recast"] if keys["recast"] == "auto" else float(keys["recast"])
    try:
        return Settings(**parse_settings(keys))
    except ProtocolError as exc:
        raise ValueError(str(exc)) from None


def pyramid_source(vcfg: Mapping, camera, settings: Settings):
    """A :class:`~lfnet.serve.pyramid.PyramidSource` for ``volume.path=X.ome.zarr`` with ``volume.level=auto`` (its
    coarse level for the drags at ``settings.drag_scale``, the finer region in view when still); ``None`` for any
    other volume, or a pinned ``volume.level`` (that level, whole, as :func:`build_volume` reads it)."""
    from pathlib import Path

    from lfnet.io.ome_zarr.read import is_ome_zarr

    path = vcfg.get("path")
    if not path or vcfg.get("level", "auto") not in ("auto", None) or not is_ome_zarr(Path(str(path)).expanduser()):
        return None
    from .pyramid import PyramidSource

    pct = vcfg.get("percentiles")
    compact = vcfg.get("compact", "auto")
    compact = compact if isinstance(compact, bool) else {"true": True, "false": False}.get(str(compact), "auto")
    return PyramidSource.open(Path(str(path)).expanduser(), camera, drag_scale=settings.drag_scale,
                              memory_budget=vcfg.get("memory_budget"), compact=compact,
                              percentiles=tuple(pct) if pct is not None else None,
                              intensity=str(vcfg.get("intensity") or "auto"))  # fmt: skip


def build_scene(cfg: Mapping) -> LiveScene:
    """The :class:`LiveScene` of a ``conf/serve.yaml`` config (the same scene groups as ``lfnet-synth``); an
    OME-Zarr pyramid through :func:`pyramid_source`."""
    from lfnet.display.looking_glass import display_camera

    settings = _initial_settings(cfg)
    display = cfg.get("display")
    layout = None
    if display:
        from lfnet.display.looking_glass import device

        camera = display_camera(display, cfg)
        layout = (device(display).cols, device(display).rows)
    else:
        camera = build_camera(cfg["camera"])
    source = pyramid_source(cfg["volume"], camera, settings)
    volume = build_volume(cfg["volume"]) if source is None else source.coarse
    tf = build_tf(cfg.get("tf") or {}, volume)
    return LiveScene(
        volume,
        tf,
        camera,
        build_settings(cfg.get("render")),
        layout=layout,
        keep_cone=bool(display),
        settings=settings,
        layering=build_layering(cfg.get("layering"), settings.layers),
        reliability=build_reliability(cfg.get("reliability")),
        refine_steps=int(cfg.get("refine_steps", 0)),
        depth_path=str(cfg.get("depth_path", "auto")),
        exact_chunk=int(cfg.get("exact_chunk", 8)),
        max_pixels=int(cfg.get("max_pixels", 1 << 24)),
        source=source,
    )


#: the warm-up's views are this small: the kernels it loads do not depend on the size, the volume's preparation is
#: shared, and a full-size warm-up would delay the address line by a whole light field's work
WARMUP_SIZE = 16


def warm_up(scene: LiveScene) -> float:
    """One warp, one refinement and one exact view of the scene at :data:`WARMUP_SIZE`², so that the first frame
    does not pay for loading the kernels or preparing the volume; returns the ms it took."""
    t0 = time.perf_counter()
    cam = scene.base_camera
    small = LiveScene(scene.volume, scene.tf, cam.with_(width=WARMUP_SIZE, height=WARMUP_SIZE), scene.render_settings,
                      layout=scene.layout, keep_cone=scene.keep_cone, settings=scene.settings,
                      layering=scene.layering, reliability=scene.reliability, refine_steps=scene.refine_steps,
                      depth_path=scene.depth_path, exact_chunk=scene.exact_chunk)  # fmt: skip
    state = small.initial_state()
    warped = small.warp(state)
    if state.settings.recast:
        small.refine(state, warped)
    small.exact(state, small.exact_chunks(state)[0][:1])
    return 1e3 * (time.perf_counter() - t0)


def serve(cfg: Mapping) -> None:
    """Run ``lfnet-serve`` until interrupted (Ctrl-C)."""
    import uvicorn

    from .app import create_app

    host, port = str(cfg.get("host", "127.0.0.1")), int(cfg.get("port", 8765))
    if not 0 <= port < 65536:
        raise ValueError(f"port must lie in [0, 65535]; got {port}")
    _initial_settings(cfg)  # bad settings fail before the scene is built
    warning = check_host(host)
    if warning:
        print(warning, file=sys.stderr, flush=True)
    print(f"building the scene ({describe_volume(cfg['volume'])}) ...", file=sys.stderr, flush=True)
    scene = build_scene(cfg)
    if cfg.get("warmup", True):
        ms = warm_up(scene)
        print(f"kernels warm ({ms:.0f} ms)", file=sys.stderr, flush=True)
    app = create_app(scene, refine_after_ms=float(cfg.get("refine_after_ms", 150)),
                     max_clients=int(cfg.get("max_clients", 8)))  # fmt: skip
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise ValueError(f"cannot bind {host}:{port}: {exc.strerror or exc}") from None
    bound = sock.getsockname()[1]
    shown = f"[{host}]" if ":" in host else host
    # messages are bounded by the protocol (16 KiB); the transport refuses anything past 1 MiB outright
    config = uvicorn.Config(app, log_level=str(cfg.get("log_level", "warning")), ws_max_size=1 << 20,
                            ws="websockets-sansio", lifespan="off")  # fmt: skip

    class _Server(uvicorn.Server):
        async def startup(self, sockets=None):
            await super().startup(sockets=sockets)
            if not self.should_exit:
                print(f"http://{shown}:{bound}/", flush=True)

    _Server(config).run(sockets=[sock])


def launch(overrides=(), timeout: float = 600.0, stderr=None) -> tuple[subprocess.Popen, str]:
    """Start ``lfnet-serve port=0 OVERRIDES`` in a child process and wait for its address line (tests, benchmarks,
    notebooks); returns ``(process, "http://127.0.0.1:PORT/")``. Stop it with ``process.terminate()``.

    Raises:
        RuntimeError: when the server exits, or prints no address within ``timeout`` seconds (with its stderr,
            when ``stderr=subprocess.PIPE``).
    """
    cmd = [sys.executable, "-m", "lfnet.cli.serve", "port=0", *overrides]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=stderr, text=True)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith("http://"):
            return proc, line.strip()
        if not line and proc.poll() is not None:
            break
    proc.kill()
    err = proc.stderr.read()[-2000:] if proc.stderr is not None else ""
    raise RuntimeError(f"lfnet-serve printed no address line {err}".strip())
