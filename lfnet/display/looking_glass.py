"""Looking Glass displays: device presets, the horizontal-only camera sweep and quilt files.

Device table (Looking Glass's documentation, "Quilts" — quilt settings by device, checked in 2026; the
aspect is the display's width / height, the ``a`` of the file name):

============================  =========  ===========  ========  ============================
``display=``                  cols×rows  quilt (px)   aspect    panel
============================  =========  ===========  ========  ============================
``lkg_go``                    11 × 6     4092 × 4092  0.5625    Go, 1440 × 2560 (9:16)
``lkg_portrait``              8 × 6      3360 × 3360  0.75      Portrait, 1536 × 2048 (3:4)
``lkg_16_landscape``          7 × 7      5999 × 5999  1.7778    16" landscape (16:9)
``lkg_16_portrait``           11 × 6     5995 × 6000  0.5625    16" portrait (9:16)
``lkg_32_landscape``          7 × 7      8190 × 8190  1.7778    32" landscape (16:9)
``lkg_32_portrait``           11 × 6     8184 × 8184  0.5625    32" portrait (9:16)
``lkg_65``                    8 × 9      8192 × 8192  1.7778    65" (16:9)
``lkg_legacy``                5 × 9      4096 × 4096  1.6       original 8.9" (2560 × 1600)
============================  =========  ===========  ========  ============================

The legacy entry is the original HoloPlay "hi-res" quilt (45 views of 819 × 455 in 4096²). Where the
resolution is not a multiple of the tile count (65": 8192 / 9 rows; legacy), tiles are ``floor(size / n)``
and the spare pixels pad the top and the right of the quilt, as the vendor documents.

Quilt convention (vendor and :func:`lfnet.lightfield.quilt`): view 0 — the *leftmost* camera — is the
bottom-left tile; views run to the right, then upwards; the top-right tile is the rightmost camera.

Metadata: the vendor's software reads the layout from the file name ``…_qs{cols}x{rows}a{aspect}.png``; the
Looking Glass Go also reads a *sidecar* ``<image>.json`` (``{"mediaType": "quilt", "quilt_settings":
{"viewX", "viewY", "viewTotal", "aspect", "invertViews"}, ...}``), and Looking Glass apps read and write a
JSON in the image's EXIF ``UserComment`` (``LKGNumViews``, ``LKGRows``, ``LKGColumns``, ``LKGAspect``,
``LKGType``). :func:`write_quilt` writes all three.

Camera (:func:`lkg_camera`): the views form lfnet's ``1 × N`` grid (``N = cols·rows``), view ``k`` at grid
column ``k``, so the quilt order is lfnet's view order. The cameras sit on a horizontal line at distance ``D``
from the volume centre, spread over the device's view cone (≈ 40°) as seen from the centre, and are sheared
(off-axis) to converge on the centre (``convergence = D``). The reference view — the one ray-cast, from which
the others are warped — is lfnet's ``(0, N // 2)``: the camera on the axis through the volume centre. With an
even ``N`` the sweep therefore has one more view on the left than on the right (``−N/2 … N/2 − 1`` steps; for
48 views over 40° the cone is shifted by half a step, 0.43°). ``fov_deg`` defaults to 14° (vertical), the
HoloPlay camera's field of view, and ``D = size / tan(fov/2)`` frames a box of half-height ``size``.

Views are rendered with square pixels at the device's aspect, with as many pixels as a quilt tile
(:meth:`LookingGlassDevice.view_size`); :func:`write_quilt` resamples them to the tile size, which the
display stretches back to its aspect.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lfnet.camera import LightFieldCamera
from lfnet.images import PNG_LEVEL, to_uint8
from lfnet.jsonio import dumps
from lfnet.lightfield import check_lightfield, quilt, quilt_filename

__all__ = ["DEVICES", "LookingGlassDevice", "device", "display_camera", "lkg_camera", "quilt_metadata", "write_quilt"]

DEFAULT_VIEW_CONE_DEG = 40.0
DEFAULT_FOV_DEG = 14.0


@dataclass(frozen=True)
class LookingGlassDevice:
    """One Looking Glass model's quilt settings (see the module table)."""

    name: str
    label: str
    cols: int
    rows: int
    quilt_width: int
    quilt_height: int
    aspect: float
    view_cone_deg: float = DEFAULT_VIEW_CONE_DEG

    @property
    def n_views(self) -> int:
        return self.cols * self.rows

    @property
    def tile_size(self) -> tuple[int, int]:
        """``(width, height)`` of one quilt tile: ``floor(quilt size / tiles)``."""
        return self.quilt_width // self.cols, self.quilt_height // self.rows

    def view_size(self, scale: float = 1.0) -> tuple[int, int]:
        """``(width, height)`` to render each view at: square pixels, the device's aspect, and (for
        ``scale=1``) the pixel count of a tile. ``scale`` shrinks both sides (a quicker preview)."""
        tw, th = self.tile_size
        area = tw * th * float(scale) ** 2
        h = max(1, round(math.sqrt(area / self.aspect)))
        w = max(1, round(h * self.aspect))
        return w, h

    @property
    def quilt_filename(self) -> str:
        """``quilt_qs{cols}x{rows}a{aspect}.png`` (the name Looking Glass software parses)."""
        return quilt_filename(self.cols, self.rows, self.aspect)


DEVICES: dict[str, LookingGlassDevice] = {
    d.name: d
    for d in (
        LookingGlassDevice("lkg_go", "Looking Glass Go", 11, 6, 4092, 4092, 0.5625),
        LookingGlassDevice("lkg_portrait", "Looking Glass Portrait", 8, 6, 3360, 3360, 0.75),
        LookingGlassDevice("lkg_16_landscape", 'Looking Glass 16" (landscape)', 7, 7, 5999, 5999, 16 / 9),
        LookingGlassDevice("lkg_16_portrait", 'Looking Glass 16" (portrait)', 11, 6, 5995, 6000, 0.5625),
        LookingGlassDevice("lkg_32_landscape", 'Looking Glass 32" (landscape)', 7, 7, 8190, 8190, 16 / 9),
        LookingGlassDevice("lkg_32_portrait", 'Looking Glass 32" (portrait)', 11, 6, 8184, 8184, 0.5625),
        LookingGlassDevice("lkg_65", 'Looking Glass 65"', 8, 9, 8192, 8192, 16 / 9),
        LookingGlassDevice("lkg_legacy", 'Looking Glass (original 8.9")', 5, 9, 4096, 4096, 1.6),
    )
}


def device(name: str | LookingGlassDevice) -> LookingGlassDevice:
    """The preset ``name`` (``display=NAME``).

    Raises:
        ValueError: for an unknown name (the message lists the known ones).
    """
    if isinstance(name, LookingGlassDevice):
        return name
    if name not in DEVICES:
        raise ValueError(f"unknown display {name!r}; known: {', '.join(DEVICES)}")
    return DEVICES[name]


def lkg_camera(
    display: str | LookingGlassDevice,
    *,
    view_cone_deg: float | None = None,
    fov_deg: float = DEFAULT_FOV_DEG,
    size: float = 0.6,
    direction=(0.0, 0.0, 1.0),
    up=(0.0, 1.0, 0.0),
    scale: float = 1.0,
    margin: float = 0.9,
) -> LightFieldCamera:
    """The horizontal-only light-field camera for a Looking Glass device (see the module docstring).

    Args:
        display: a device name (``"lkg_portrait"``, ...) or a :class:`LookingGlassDevice`.
        view_cone_deg: the angle the sweep spans as seen from the volume centre (default: the device's, 40°).
        fov_deg: vertical field of view of every view.
        size: half the height of the convergence plane's window, world units (the volume's longest side is 1).
        direction: from the volume centre towards the reference camera.
        up: approximate up vector.
        scale: shrink the per-view size (1 = the quilt tile's pixel count).
        margin: near/far hug the box: ``D ∓ margin``.

    Returns:
        A :class:`~lfnet.camera.LightFieldCamera` with ``rows=1``, ``cols=N``, ``baseline = 2·D·tan(cone/2) /
        (N − 1)``, ``convergence = D``, looking at the origin.

    >>> cam = lkg_camera("lkg_portrait")
    >>> cam.grid, (cam.width, cam.height), cam.reference_index
    ((1, 48), (420, 560), (0, 24))
    """
    dev = device(display)
    cone = dev.view_cone_deg if view_cone_deg is None else float(view_cone_deg)
    if not (0.0 <= cone < 180.0):
        raise ValueError(f"view_cone_deg must lie in [0, 180); got {cone}")
    if not (0.0 < fov_deg < 180.0):
        raise ValueError(f"fov_deg must lie in (0, 180); got {fov_deg}")
    if not (size > 0 and math.isfinite(size)):
        raise ValueError(f"size must be positive; got {size}")
    dist = size / math.tan(math.radians(fov_deg) / 2.0)
    n = dev.n_views
    baseline = 2.0 * dist * math.tan(math.radians(cone) / 2.0) / max(n - 1, 1)
    w, h = dev.view_size(scale)
    dvec = np.asarray(direction, dtype=np.float64)
    if dvec.shape != (3,) or not np.isfinite(dvec).all() or np.linalg.norm(dvec) == 0:
        raise ValueError(f"direction must be a non-zero 3-vector; got {direction!r}")
    eye = tuple(float(v) for v in dvec / np.linalg.norm(dvec) * dist)
    return LightFieldCamera(
        rows=1,
        cols=n,
        baseline=baseline,
        fov_deg=float(fov_deg),
        width=w,
        height=h,
        near=max(dist - margin, 1e-3),
        far=dist + margin,
        eye=eye,
        target=(0.0, 0.0, 0.0),
        up=tuple(float(u) for u in up),
        convergence=dist,
    )


def display_camera(display: str, cfg: Mapping) -> LightFieldCamera:
    """The sweep that a command's ``display=lkg_*`` asks for: :func:`lkg_camera` seen from ``camera.direction``,
    its view cone ``display_view_cone`` degrees (null: the device's); the other keys of ``cfg`` are not read."""
    cam_cfg = cfg.get("camera") or {}
    cone = cfg.get("display_view_cone")
    return lkg_camera(str(display), view_cone_deg=None if cone is None else float(cone),
                      direction=tuple(cam_cfg.get("direction") or (0.0, 0.0, 1.0)))  # fmt: skip


def quilt_metadata(display: str | LookingGlassDevice) -> dict:
    """The vendor's metadata for a quilt of this device: the Go's sidecar JSON and the EXIF ``UserComment``."""
    dev = device(display)
    return {
        "sidecar": {
            "mediaType": "quilt",
            "quilt_settings": {
                "viewX": dev.cols,
                "viewY": dev.rows,
                "viewTotal": dev.n_views,
                "aspect": round(dev.aspect, 4),
                "invertViews": False,
            },
            "focus": 0.0,
            "zoom": 1,
        },
        "exif_user_comment": {
            "LKGNumViews": dev.n_views,
            "LKGRows": dev.rows,
            "LKGColumns": dev.cols,
            "LKGAspect": round(dev.aspect, 2),
            "LKGType": "Image",
        },
    }


def write_quilt(lightfield: torch.Tensor, display: str | LookingGlassDevice, out_dir, name: str | None = None) -> Path:
    """Write the device's quilt PNG (at its resolution), its sidecar JSON and EXIF metadata.

    Args:
        lightfield: ``[V, 3, H, W]`` in [0, 1], ``V`` = the device's view count, view 0 the leftmost camera
            (lfnet's ``1 × N`` grid from :func:`lkg_camera`).
        display: the device.
        out_dir: the folder to write into.
        name: the file name (default ``quilt_qs{C}x{R}a{A}.png``).

    Returns:
        The PNG's path; ``<png>.json`` beside it is the sidecar.

    Raises:
        ValueError: when the view count does not match the device.
    """
    from PIL import Image

    dev = device(display)
    check_lightfield(lightfield, (1, dev.n_views), batched=False, name=f"light field for {dev.name}")
    tw, th = dev.tile_size
    lf = lightfield.detach().float().cpu()
    if lf.shape[-2:] != (th, tw):
        lf = torch.nn.functional.interpolate(lf, size=(th, tw), mode="bilinear", align_corners=False, antialias=True)
    img = quilt(lf.clamp(0, 1), (1, dev.n_views), dev.cols, dev.rows, size=(dev.quilt_width, dev.quilt_height))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / (name or dev.quilt_filename)
    meta = quilt_metadata(dev)
    pil = Image.fromarray(np.ascontiguousarray(to_uint8(img[:3])), "RGB")
    exif = Image.Exif()
    exif.get_ifd(0x8769)[0x9286] = b"ASCII\0\0\0" + json.dumps(meta["exif_user_comment"]).encode("ascii")
    pil.save(path, format="PNG", exif=exif.tobytes(), compress_level=PNG_LEVEL)
    (path.parent / (path.name + ".json")).write_text(dumps(meta["sidecar"], indent=2) + "\n")
    return path
