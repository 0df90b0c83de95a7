"""Build a scene (volume, transfer function, camera, render settings) from plain config mappings.

The commands (``lfnet-synth``, ``lfnet-bench``, the sweep, ``lfnet-generate``) share these so that one set of
config keys means the same thing everywhere: the groups ``conf/volume/``, ``conf/tf/``, ``conf/camera/`` and
``conf/render/``. A built-in phantom is a Hydra ``_target_`` (``volume.phantom._target_``), so ``lfnet`` never
imports ``data_gen``. Camera, TF and render settings are read key by key rather than instantiated whole,
because the benchmark and the sweep merge partial mappings per scene and per point; their defaults are those of
``conf/camera/default.yaml`` and :class:`lfnet.render.RenderSettings`, each written once.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from pathlib import Path

from lfnet.camera import LightFieldCamera
from lfnet.render import LayerSettings, RenderSettings, Shading
from lfnet.synthesis.reliability import ReliabilitySettings
from lfnet.transfer import TransferFunction, default_preset
from lfnet.volume import Volume, load_volume

__all__ = [
    "build_camera",
    "build_layering",
    "build_reliability",
    "build_settings",
    "build_synthesis",
    "build_tf",
    "build_volume",
    "describe_volume",
    "memory_fraction",
]


def _get(cfg: Mapping, key: str, default=None):
    v = cfg.get(key, default) if cfg is not None else default
    return default if v is None else v


def build_volume(cfg: Mapping, camera=None) -> Volume:
    """``path`` (any format :func:`lfnet.volume.load_volume` reads) or a built-in ``phantom`` (a Hydra node with
    a ``_target_``, e.g. ``data_gen.phantoms.head``) called with ``seed`` and ``shape``. An OME-Zarr ``path`` is read
    at ``level`` (``auto``: what ``camera``'s views need, within their frusta) within ``memory_budget``."""
    path = cfg.get("path")
    if path:
        pct = cfg.get("percentiles")
        compact = cfg.get("compact", "auto")
        compact = compact if isinstance(compact, bool) else str(compact if compact is not None else "auto")
        level = cfg.get("level", "auto")
        return load_volume(Path(str(path)).expanduser(), percentiles=tuple(pct) if pct is not None else None,
                           series=cfg.get("series"), intensity=str(cfg.get("intensity") or "auto"),
                           compact={"true": True, "false": False}.get(compact, compact),
                           downsample=int(cfg.get("downsample") or 1),
                           level="auto" if level is None else level, memory_budget=cfg.get("memory_budget"),
                           camera=camera)  # fmt: skip
    node = cfg.get("phantom")
    if not isinstance(node, Mapping) or "_target_" not in node:
        raise ValueError(
            f"volume: set path=FILE or a phantom with a _target_ (e.g. volume=head or volume=heart); got {node!r}"
        )
    import hydra.utils
    from hydra.errors import InstantiationException

    shape = tuple(int(s) for s in _get(cfg, "shape", (128, 128, 128)))
    try:
        return hydra.utils.instantiate(dict(node), seed=int(_get(cfg, "seed", 0)), shape=shape)
    except InstantiationException as exc:
        raise ValueError(f"volume.phantom: cannot build {node['_target_']!r}: {exc}") from exc


def describe_volume(cfg: Mapping) -> str:
    """What ``cfg`` will load, for progress messages: the file or the phantom's target."""
    if cfg.get("path"):
        return str(cfg["path"])
    node = cfg.get("phantom")
    return str(node.get("_target_") if isinstance(node, Mapping) else node)


@functools.cache
def _camera_defaults() -> dict:
    """``conf/camera/default.yaml``: the one place the camera's defaults are written."""
    from omegaconf import OmegaConf

    from lfnet.config.hydra import conf_dir

    return dict(OmegaConf.to_container(OmegaConf.load(conf_dir() / "camera" / "default.yaml"), resolve=True))


def build_tf(cfg: Mapping, volume: Volume | None = None) -> TransferFunction:
    """``path`` (a ParaView JSON preset or an Inviwo ``.itf``, its data values mapped like the volume's),
    ``random_seed`` (a random TF) or a ``preset`` name (default: the modality's preset for a file — ``ct_skin``
    for a CT — else the phantom's)."""
    mapping = volume.meta.get("intensity") if volume is not None else None
    if cfg.get("path"):
        return TransferFunction.from_file(Path(str(cfg["path"])).expanduser(), mapping=mapping)
    if cfg.get("random_seed") is not None:
        return TransferFunction.random(int(cfg["random_seed"]))
    preset = cfg.get("preset")
    if preset is None and volume is not None:
        preset = default_preset(volume.meta.get("modality"))
    if preset is None:
        kind = (volume.name.split("_")[0] if volume is not None else "head") or "head"
        preset = f"{kind}_skin" if kind == "head" else f"{kind}_vessels"
        if preset not in TransferFunction.presets():
            preset = "grey_ramp"
    return TransferFunction.preset(str(preset))


def build_camera(cfg: Mapping) -> LightFieldCamera:
    """A light-field camera looking at the volume from ``distance`` along ``direction`` (or an explicit
    ``eye``/``target``/``up``; then ``near``/``far`` are required). Missing keys take the values of
    ``conf/camera/default.yaml``."""
    cfg = {**_camera_defaults(), **{k: v for k, v in dict(cfg or {}).items() if v is not None}}
    common = dict(
        rows=int(cfg["rows"]),
        cols=int(cfg["cols"]),
        baseline=float(cfg["baseline"]),
        fov_deg=float(cfg["fov_deg"]),
        width=int(cfg["width"]),
        height=int(cfg["height"]),
        convergence=float(cfg["convergence"]) if cfg.get("convergence") is not None else None,
        clip_depth=float(cfg["clip_depth"]) if cfg.get("clip_depth") is not None else None,
    )
    for key in ("rows", "cols", "width", "height"):
        if common[key] < 1:
            raise ValueError(f"camera.{key} must be a positive integer; got {common[key]}")
    if common["baseline"] < 0:
        raise ValueError(f"camera.baseline must be >= 0; got {common['baseline']}")
    if cfg.get("eye") is not None:
        return LightFieldCamera(
            eye=tuple(cfg["eye"]),
            target=tuple(_get(cfg, "target", (0.0, 0.0, 0.0))),
            up=tuple(_get(cfg, "up", (0.0, 1.0, 0.0))),
            near=float(cfg["near"]),
            far=float(cfg["far"]),
            **common,
        )
    cam = LightFieldCamera.looking_at_volume(
        distance=float(cfg["distance"]),
        direction=tuple(cfg["direction"]),
        **common,
    )
    if cfg.get("near") is not None or cfg.get("far") is not None:
        cam = cam.with_(near=float(_get(cfg, "near", cam.near)), far=float(_get(cfg, "far", cam.far)))
    return cam


def build_layering(cfg: Mapping | None, layers: int = 1) -> LayerSettings:
    """The layer settings (``conf/layering/default.yaml``) with ``max_layers = layers``; unknown keys are an error."""
    cfg = dict(cfg or {})
    known = {f.name for f in dataclasses.fields(LayerSettings)} - {"max_layers"}
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise ValueError(f"unknown layering setting(s) {unknown}; known: {', '.join(sorted(known))}")
    floor = cfg.get("transmittance_floor")
    kw = {k: float(cfg[k]) for k in ("tolerance_px", "min_alpha", "merge_px") if k in cfg}
    if "warp" in cfg:
        kw["warp"] = str(cfg["warp"])
    if isinstance(layers, bool) or int(layers) != layers:
        raise ValueError(f"layers must be an integer in [1, 8]; got {layers!r}")
    return LayerSettings(max_layers=int(layers), transmittance_floor=None if floor is None else float(floor), **kw)


def build_reliability(cfg: Mapping | None) -> ReliabilitySettings:
    """The reliability thresholds (``conf/reliability/default.yaml``); unknown keys are an error."""
    cfg = dict(cfg or {})
    known = {f.name for f in dataclasses.fields(ReliabilitySettings)}
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise ValueError(f"unknown reliability setting(s) {unknown}; known: {', '.join(sorted(known))}")
    return ReliabilitySettings(**{k: v if k == "method" else float(v) for k, v in cfg.items()})


def memory_fraction(cfg: Mapping | None) -> float:
    """``render.memory_fraction``: the share of the available memory a run may use (:mod:`lfnet.stability.cost`)."""
    from lfnet.stability.cost import DEFAULT_MEMORY_FRACTION

    v = (cfg or {}).get("memory_fraction")
    return DEFAULT_MEMORY_FRACTION if v is None else float(v)


#: the top-level keys of ``conf/synthesis/default.yaml`` that :func:`build_synthesis` reads
SYNTHESIS_KEYS = ("heuristic", "refine_steps", "recast", "layers", "references", "depth_path", "render_backend",
                  "warp_backend", "predict", "target_psnr", "budget_ms", "check_rays")  # fmt: skip


def build_synthesis(cfg: Mapping, mask=None):
    """The :class:`lfnet.synthesis.settings.SynthesisSettings` of a command's config: the keys of the ``synthesis``
    group (``conf/synthesis/default.yaml``: heuristic, refine_steps, recast, layers, references, depth_path,
    backends, predict, target_psnr, budget_ms, check_rays), its ``reliability`` and ``layering`` groups and ``render``
    (:func:`build_settings`); ``mask`` is the learned mask already loaded (``mask=learned``), or ``None``. Missing
    keys take the dataclass defaults."""
    from lfnet.synthesis.settings import SynthesisSettings, parse_layers

    kw = {k: cfg[k] for k in SYNTHESIS_KEYS if cfg.get(k) is not None}
    layers = parse_layers(kw.get("layers", 1))
    kw["layers"] = layers
    if "refine_steps" in kw:
        kw["refine_steps"] = int(kw["refine_steps"])
    return SynthesisSettings(**kw, reliability=build_reliability(cfg.get("reliability")),
                             layering=build_layering(cfg.get("layering"), 4 if layers == "auto" else layers),
                             render=build_settings(cfg.get("render")), mask=mask)  # fmt: skip


def build_settings(cfg: Mapping | None) -> RenderSettings:
    """Render settings from ``step``, ``early_termination``, ``empty_space_skipping``, ``shading`` (bool; with
    ``gradient`` ``sobel``/``central`` and ``surface_steps`` for it),
    ``background``, ``dtype``, ``brick_size``, ``lut_size``, ``preintegrated``, ``preintegration_size``, ``jitter``,
    ``jitter_seed``, ``max_samples_per_ray`` (``memory_fraction`` is read by :func:`memory_fraction`)."""
    cfg = cfg or {}
    kw = {}
    keys = (
        "step",
        "early_termination",
        "empty_space_skipping",
        "brick_size",
        "dtype",
        "lut_size",
        "preintegrated",
        "preintegration_size",
        "jitter",
        "jitter_seed",
        "max_samples_per_ray",
    )
    for key in keys:
        if key in cfg:
            kw[key] = cfg[key]
    if cfg.get("background") is not None:
        kw["background"] = tuple(float(c) for c in cfg["background"])
    if cfg.get("shading"):
        shade = {k: cfg[k] for k in ("gradient", "surface_steps") if cfg.get(k) is not None}
        kw["shading"] = Shading(**{k: (int(v) if k == "surface_steps" else str(v)) for k, v in shade.items()})
    if kw.get("step") is not None:
        kw["step"] = float(kw["step"])
    if kw.get("max_samples_per_ray") is not None:
        kw["max_samples_per_ray"] = int(float(kw["max_samples_per_ray"]))
    return RenderSettings(**kw)
