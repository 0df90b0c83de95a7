"""The same scene rendered by VTK's CPU ray caster (``vtkFixedPointVolumeRayCastMapper``), offscreen.

:func:`render_vtk` drives VTK with lfnet's conventions (DESIGN §3–4) so that its images can be compared with
:func:`lfnet.render.render` (shading off, black background) and timed against it:

* **Placement**: a ``vtkImageData`` with dimensions ``(W, H, D)``, spacing ``Volume.voxel_size_world`` in
  ``(x, y, z)`` order and origin at the box minimum, so VTK's box (first to last voxel centre) is lfnet's
  box; scalars are the float32 array in C order (x fastest), which is VTK's point order.
* **Transfer function**: a ``vtkColorTransferFunction`` (RGB space) and a ``vtkPiecewiseFunction`` from the
  control points, duplicates allowed (steps); opacity per ``Volume.unit_distance``
  (``ScalarOpacityUnitDistance``), linear interpolation, no shading.
* **Sampling**: ``SampleDistance = step`` (world units), every automatic adjustment off, image sample
  distance 1.
* **Cameras**: one ``vtkCamera`` per view at ``camera.view_position(v)`` looking along ``camera.forward``,
  up ``camera.true_up``, vertical view angle ``fov_deg``; sheared views shift the window centre by
  ``(shift_x / tan(θx/2), shift_y / tan(θy/2))`` (VTK's window spans ``[(c − 1)·w, (c + 1)·w]`` per axis).

Where VTK would differ and what :func:`render_vtk` does about it (PSNR of lfnet ``early_termination=0.99``
vs VTK on 64² views of 64³ volumes — a blob inside a transparent border / a smooth random volume that
fills its box; ``tests/test_vtk_peer.py`` checks a small case):

1. **Display resampling** (blob 69 → 40 dB, random 46 → 26 dB if left in). VTK draws its ray-cast image as a
   texture on a quad whose texture coordinates run from the first to the last texel *centre*
   (``vtkOpenGLRayCastImageDisplayHelper``): an in-use image of ``N`` pixels is magnified by ``N/(N − 1)``
   and linearly resampled (pixels move by up to half a pixel at its borders), then stored in 8 bits. By
   default (``image_source="raycast"``) we read the mapper's own 15-bit image instead of the framebuffer.
2. **Box faces** (random 46 → 38 dB if left in; no effect on the blob). VTK pulls each ray's entry and exit
   0.01 voxel plus 0.1 % of the in-box segment inside the box, dropping lattice samples that lfnet takes right
   at a face, and casts rays only inside a per-row bound about a pixel inside the box's silhouette. With
   ``exact_box=True`` (default) VTK gets the volume padded by a few edge-replicated voxels and six clipping
   planes on lfnet's box faces, which clip rays exactly, without the pull-in.
3. **Sample lattice** (blob 69 → 67 dB, random 46 → 37 dB if left in). lfnet samples ``t_k = k·Δs`` from the
   eye; VTK samples ``t = t_near + k·Δs`` from the ray's point on its *near plane* (``ComputeRayInfo``:
   ``steps = 1 + int(diff/dir)`` from the unclipped start). VTK's near plane is therefore put at ``Δs``
   (``vtk_near``; it must be a whole number of steps), so the lattices coincide on the optical axis and differ
   by at most ``Δs·(1/cos φ − 1)`` for a ray ``φ`` off axis (7 % of a step in the corner of a 30° square
   image) — the main residual for volumes that are opaque right at a box face; lfnet's near/clip plane is
   reproduced by a clipping plane, which clips without moving the lattice. A near plane much closer than
   ``Δs`` costs float32 precision in VTK's view-to-voxel matrix (measured: worse, not better).
4. **Early termination** (left as is; ≈ 5 dB at the 55–75 dB level). VTK stops a ray when its transmittance
   drops below 255/32767, i.e. at accumulated opacity ≥ 0.99222; lfnet's default stops at 0.99 (with
   ``early_termination=1 − 255/32767`` lfnet matches: blob 74 dB, tapered random 59 dB).
5. **Fixed point** (left as is). VTK quantises voxel values to 15 bits over the data range, interpolates in
   15-bit fixed point, looks up a 32768-entry table without interpolation, stores opacities in 15 bits
   (opacities ≤ 1e-4 are not step-corrected) and composites in 15 bits with round-up.

Timing note: time VTK before lfnet, or in another process. numba's OpenMP workers spin-wait after each
parallel region and take the cores VTK's threads need: a VTK view rendered right after an lfnet render took
80–130 ms instead of 44 ms (128³ volume, 256², 2 cores).
"""

from __future__ import annotations

import ctypes
import math
import os
import re
import statistics
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from lfnet.camera import LightFieldCamera
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume

from .vtk_offscreen import OffscreenUnavailable, import_vtk, make_window, offscreen_backend

__all__ = ["OffscreenUnavailable", "VtkResult", "offscreen_backend", "psnr", "render_vtk"]

_FP_ONE = 32767.0  # VTKKW_FP_SCALE: 1.0 in VTK's 15-bit fixed point
_POINTER = re.compile(r"^_([0-9a-fA-F]+)_p_")  # how VTK's Python wrapping prints a raw pointer
_MAX_PAD = 16


@dataclass
class VtkResult:
    """What :func:`render_vtk` returns.

    Attributes:
        rgb: ``[V, 3, H, W]`` float32 in [0, 1] (over black), lfnet's view order.
        views: the rendered view indices (order of the first axis).
        ms_per_view: median over views of one view's ``Render()`` (excluding set-up and warm-up).
        ms_total: every view's ``Render()`` plus image read-back, excluding set-up and warm-up.
        view_ms: each view's ``Render()`` time, in view order.
        setup_ms: building the VTK pipeline and the offscreen window.
        threads: ray-casting threads given to the mapper.
        step: sample distance used, world units.
        image_source: ``"raycast"`` (the mapper's 15-bit image) or ``"framebuffer"`` (8-bit, as displayed).
        window: the render-window class that provided the context (EGL or OSMesa).
        vtk_version: ``vtkVersion.GetVTKVersion()``.
    """

    rgb: torch.Tensor
    views: list[int]
    ms_per_view: float
    ms_total: float
    view_ms: list[float] = field(default_factory=list)
    setup_ms: float = 0.0
    threads: int = 1
    step: float = 0.0
    image_source: str = "raycast"
    window: str = ""
    vtk_version: str = ""


# Kept here on purpose, not lfnet.metrics.psnr: the peer runs in its own process and imports only scene types
def psnr(a, b, peak: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB of two equally shaped images (arrays or tensors); ``inf`` if equal.

    >>> round(psnr(np.zeros(4), np.full(4, 0.1)), 6)
    20.0
    """
    x = torch.as_tensor(a).to(torch.float64)
    y = torch.as_tensor(b).to(torch.float64)
    if x.shape != y.shape:
        raise ValueError(f"shapes differ: {tuple(x.shape)} vs {tuple(y.shape)}")
    mse = float(((x - y) ** 2).mean())
    return math.inf if mse == 0.0 else 10.0 * math.log10(peak * peak / mse)


def _face_padding(volume: Volume, camera: LightFieldCamera) -> int:
    """Voxels of padding that put the box's silhouette ≥ 2 pixels inside VTK's per-row ray bounds."""
    pixel = 2.0 * camera.far * camera.tan_half_fov_y / camera.height  # largest pixel footprint in the box
    return int(min(_MAX_PAD, max(2, math.ceil(2.0 * pixel / min(volume.voxel_size_world)))))


def _image_data(vtk: dict, volume: Volume, pad: int):
    """``vtkImageData`` in lfnet's placement — dims (W, H, D), spacing/origin (x, y, z) — padded by ``pad``
    edge-replicated voxels per side (the padding lies outside lfnet's box; clipping planes remove it)."""
    data = np.ascontiguousarray(volume.numpy(), dtype=np.float32)
    if pad:
        data = np.pad(data, pad, mode="edge")
    D, H, W = data.shape
    ez, ey, ex = volume.extent
    sz, sy, sx = volume.voxel_size_world
    img = vtk["data"].vtkImageData()
    img.SetDimensions(W, H, D)
    img.SetSpacing(sx, sy, sz)
    img.SetOrigin(-ex / 2.0 - pad * sx, -ey / 2.0 - pad * sy, -ez / 2.0 - pad * sz)
    # C order of a (D, H, W) array is x fastest: VTK's point order
    arr = vtk["np"].numpy_to_vtk(data.ravel(), deep=True, array_type=vtk["core"].VTK_FLOAT)
    arr.SetName("intensity")
    img.GetPointData().SetScalars(arr)
    return img


def _volume_property(vtk: dict, tf: TransferFunction, unit: float):
    ctf = vtk["rendering"].vtkColorTransferFunction()
    otf = vtk["data"].vtkPiecewiseFunction()
    ctf.SetColorSpaceToRGB()
    ctf.SetAllowDuplicateScalars(True)  # two equal positions make a step, as in lfnet
    otf.SetAllowDuplicateScalars(True)
    for p, (r, g, b, a) in zip(tf.positions.tolist(), tf.rgba.tolist()):
        ctf.AddRGBPoint(p, r, g, b)
        otf.AddPoint(p, a)
    prop = vtk["rendering"].vtkVolumeProperty()
    prop.SetColor(ctf)
    prop.SetScalarOpacity(otf)
    prop.SetScalarOpacityUnitDistance(float(unit))
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOff()
    prop.IndependentComponentsOn()
    return prop


def _window_center(camera: LightFieldCamera, view: int) -> tuple[float, float]:
    """vtkCamera window centre reproducing lfnet's sheared image window (0, 0 when not sheared).

    lfnet shifts the depth-1 image window by ``(−dc·B/Z0, +dr·B/Z0)``; VTK's window at depth 1 spans
    ``[(c − 1)·tan(θ/2), (c + 1)·tan(θ/2)]`` per axis, so ``c = shift / tan(θ/2)``.
    """
    if camera.convergence is None:
        return 0.0, 0.0
    dc, dr = camera.view_offset(view)
    sx = -dc * camera.baseline / camera.convergence
    sy = dr * camera.baseline / camera.convergence
    return sx / camera.tan_half_fov_x, sy / camera.tan_half_fov_y


def _read_raycast_image(mapper, width: int, height: int) -> np.ndarray:
    """The mapper's own ray-cast image (15-bit premultiplied RGBA) as ``[H, W, 3]`` in [0, 1], row 0 at top.

    Raises:
        ValueError: when the wrapped image pointer cannot be read (an unexpected VTK build).
    """
    image = mapper.GetRayCastImage()
    mem = image.GetImageMemorySize()
    use = image.GetImageInUseSize()
    org = image.GetImageOrigin()
    if tuple(image.GetImageViewportSize()) != (width, height):
        raise ValueError(f"ray-cast viewport {tuple(image.GetImageViewportSize())} ≠ {(width, height)}")
    out = np.zeros((height, width, 3), np.float32)
    if use[0] <= 0 or use[1] <= 0:
        return out
    m = _POINTER.match(str(image.GetImage()))
    if m is None or int(m.group(1), 16) == 0:
        raise ValueError(f"cannot read VTK's ray-cast image pointer {image.GetImage()!r}")
    n = mem[0] * mem[1] * 4
    raw = (ctypes.c_uint16 * n).from_address(int(m.group(1), 16))
    buf = np.ctypeslib.as_array(raw).reshape(mem[1], mem[0], 4)
    h = min(use[1], height - org[1])
    w = min(use[0], width - org[0])
    out[org[1] : org[1] + h, org[0] : org[0] + w] = buf[:h, :w, :3] / np.float32(_FP_ONE)  # copies
    return np.clip(out[::-1], 0.0, 1.0)  # VTK's row 0 is the bottom


def _check_arguments(volume, tf, camera, views, step, threads, image_source, vtk_near) -> tuple:
    """:func:`render_vtk`'s arguments checked and resolved: ``(views, step, threads, z_start, near_vtk)``.

    ``z_start`` is the eye depth where lfnet's rays start (its near or clip plane), ``near_vtk`` VTK's near
    clipping distance.
    """
    from lfnet.render import check_scene  # the argument check only; nothing of the marcher runs here

    check_scene(volume, tf, camera)
    if image_source not in ("raycast", "framebuffer"):
        raise ValueError(f"image_source must be 'raycast' or 'framebuffer'; got {image_source!r}")
    idx = camera.resolve_views(views)
    step = float(step) if step is not None else 0.5 * volume.unit_distance
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"step must be a positive number of world units or None; got {step}")
    if threads is None:
        threads = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    threads = max(1, int(threads))
    z_start = camera.near if camera.clip_depth is None else max(camera.near, camera.clip_depth)
    near_vtk = float(vtk_near) if vtk_near is not None else min(step, 0.5 * z_start)
    if not (0.0 < near_vtk <= z_start):
        raise ValueError(f"vtk_near must lie in (0, {z_start}]; got {vtk_near}")
    return idx, step, threads, z_start, near_vtk


@dataclass
class _Pipeline:
    """The VTK objects of one :func:`render_vtk` call: built by :func:`_build_pipeline`, then used per view."""

    vtk: dict
    mapper: Any
    near_plane: Any  # moved per view to lfnet's near/clip plane
    renderer: Any
    camera: Any
    window: Any
    window_name: str
    grab: Any  # framebuffer read-back


def _mapper(vtk: dict, volume: Volume, step: float, threads: int, pad: int):
    """The fixed-point ray-cast mapper of the (padded) volume: sample distance ``step``, no automatic adjustment."""
    mapper = vtk["volume"].vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputData(_image_data(vtk, volume, pad))
    mapper.SetBlendModeToComposite()
    mapper.SetAutoAdjustSampleDistances(0)
    mapper.SetLockSampleDistanceToInputSpacing(0)
    mapper.SetSampleDistance(step)
    mapper.SetInteractiveSampleDistance(step)
    mapper.SetImageSampleDistance(1.0)
    mapper.SetMinimumImageSampleDistance(1.0)
    mapper.SetMaximumImageSampleDistance(1.0)
    mapper.SetIntermixIntersectingGeometry(0)  # no z-buffer: rays end at the far plane
    mapper.SetNumberOfThreads(threads)
    return mapper


def _clipping_planes(vtk: dict, volume: Volume, exact_box: bool):
    """The mapper's clipping planes: lfnet's near/clip plane (placed per view) and, for ``exact_box``, lfnet's
    six box faces. Returns ``(planes, near_plane)``."""
    D = vtk["data"]
    planes = D.vtkPlaneCollection()
    near_plane = D.vtkPlane()  # lfnet's near/clip plane: clips rays without moving VTK's sample lattice
    planes.AddItem(near_plane)
    if exact_box:
        ez, ey, ex = volume.extent
        half = np.array([ex, ey, ez]) / 2.0
        for axis in range(3):
            for sign in (1.0, -1.0):  # normals point into the box: VTK keeps the normal's side
                p = D.vtkPlane()
                origin = np.zeros(3)
                origin[axis] = -sign * half[axis]
                normal = np.zeros(3)
                normal[axis] = sign
                p.SetOrigin(*origin)
                p.SetNormal(*normal)
                planes.AddItem(p)
    return planes, near_plane


def _build_pipeline(
    vtk: dict,
    volume: Volume,
    tf: TransferFunction,
    camera: LightFieldCamera,
    step: float,
    threads: int,
    exact_box: bool,
) -> _Pipeline:
    """Image data, transfer functions, mapper, renderer and offscreen window for ``camera``'s image size."""
    R = vtk["rendering"]
    pad = _face_padding(volume, camera) if exact_box else 0
    mapper = _mapper(vtk, volume, step, threads, pad)
    planes, near_plane = _clipping_planes(vtk, volume, exact_box)
    mapper.SetClippingPlanes(planes)

    actor = R.vtkVolume()
    actor.SetMapper(mapper)
    actor.SetProperty(_volume_property(vtk, tf, volume.unit_distance))
    ren = R.vtkRenderer()
    ren.SetBackground(0.0, 0.0, 0.0)
    ren.AddVolume(actor)
    cam = ren.GetActiveCamera()  # created now, so the renderer never resets it later

    win, win_name = make_window(vtk, camera.width, camera.height)
    win.AddRenderer(ren)
    grab = R.vtkWindowToImageFilter()
    grab.SetInput(win)
    grab.SetInputBufferTypeToRGB()
    grab.ReadFrontBufferOff()  # the offscreen back buffer holds the image
    return _Pipeline(vtk, mapper, near_plane, ren, cam, win, win_name, grab)


def _set_view(pipe: _Pipeline, camera: LightFieldCamera, v: int, near_vtk: float, z_start: float) -> None:
    """Point VTK's camera (and lfnet's near/clip plane) at view ``v``."""
    fwd = camera.forward
    pos = camera.view_position(v)
    cam = pipe.camera
    cam.SetPosition(*pos)
    cam.SetFocalPoint(*(pos + fwd))
    cam.SetViewUp(*camera.true_up)
    cam.SetViewAngle(camera.fov_deg)
    cam.SetWindowCenter(*_window_center(camera, v))
    cam.SetClippingRange(near_vtk, camera.far)
    pipe.near_plane.SetOrigin(*(pos + z_start * fwd))
    pipe.near_plane.SetNormal(*fwd)  # keeps eye depths >= z_start


def _read_framebuffer(pipe: _Pipeline, width: int, height: int) -> np.ndarray:
    """The displayed 8-bit image as ``[H, W, 3]`` in [0, 1], row 0 at top."""
    grab = pipe.grab
    grab.Modified()
    grab.Update()
    out = grab.GetOutput()
    w, h, _ = out.GetDimensions()
    if (w, h) != (width, height):
        raise RuntimeError(f"VTK returned a {w}×{h} image for a {width}×{height} window")
    arr = pipe.vtk["np"].vtk_to_numpy(out.GetPointData().GetScalars()).reshape(height, width, -1)[:, :, :3]
    return arr[::-1].astype(np.float32) / 255.0  # VTK's row 0 is the bottom


def _render_views(
    pipe: _Pipeline,
    camera: LightFieldCamera,
    idx: list[int],
    near_vtk: float,
    z_start: float,
    warmup: bool,
    source: str,
) -> tuple[np.ndarray, list[float], float, str]:
    """Render (after an optional warm-up pass) and read back every view of ``idx``, timing each ``Render()``.

    Returns:
        ``(images [V, H, W, 3], view_ms, ms_total, source)``; ``source`` becomes ``"framebuffer"`` when the
        ray-cast image cannot be read.
    """
    W, H = camera.width, camera.height
    if warmup:
        for v in idx:
            _set_view(pipe, camera, v, near_vtk, z_start)
            pipe.window.Render()
    images = np.empty((len(idx), H, W, 3), np.float32)
    view_ms = []
    t_all = time.perf_counter()
    for i, v in enumerate(idx):
        _set_view(pipe, camera, v, near_vtk, z_start)
        t = time.perf_counter()
        pipe.window.Render()
        view_ms.append(1e3 * (time.perf_counter() - t))
        if source == "raycast":
            try:
                images[i] = _read_raycast_image(pipe.mapper, W, H)
                continue
            except ValueError as exc:  # an unexpected wrapping: fall back to the displayed image, loudly
                warnings.warn(f"{exc}; using the 8-bit framebuffer instead", RuntimeWarning, stacklevel=3)
                source = "framebuffer"
        images[i] = _read_framebuffer(pipe, W, H)
    ms_total = 1e3 * (time.perf_counter() - t_all)
    got = pipe.camera.GetClippingRange()
    if abs(got[0] - near_vtk) > 1e-9 * max(1.0, near_vtk) or abs(got[1] - camera.far) > 1e-9 * camera.far:
        raise RuntimeError(f"VTK changed the clipping range to {got}; expected {(near_vtk, camera.far)}")
    return images, view_ms, ms_total, source


# the first arguments are lfnet.render.render's, on purpose (the benchmark calls both alike); no code is shared, since
# the peer must not depend on the marcher it is compared with
def render_vtk(
    volume: Volume,
    tf: TransferFunction,
    camera: LightFieldCamera,
    views="all",
    step: float | None = None,
    threads: int | None = None,
    warmup: bool = True,
    *,
    image_source: str = "raycast",
    exact_box: bool = True,
    vtk_near: float | None = None,
) -> VtkResult:
    """Render ``views`` of ``camera`` with VTK's fixed-point CPU ray caster, offscreen (EGL or OSMesa).

    The scene matches :func:`lfnet.render.render` with shading off and a black background; the keyword-only
    options control the three fixes described in the module docstring (defaults: all on).

    Args:
        volume: the scalar volume (lfnet world placement).
        tf: transfer function (alpha per ``volume.unit_distance``).
        camera: the light-field camera grid (parallel or sheared views; ``clip_depth`` honoured).
        views: ``"all"``, ``"reference"`` or a list of view indices.
        step: sample distance in world units (``None``: half a voxel, lfnet's default).
        threads: ray-casting threads (``None``: every core this process may use).
        warmup: render every view once before timing (the first render builds VTK's tables).
        image_source: ``"raycast"`` reads the mapper's 15-bit image; ``"framebuffer"`` grabs the displayed
            8-bit image with ``vtkWindowToImageFilter`` (resampled by VTK's display, see the module docs).
        exact_box: pad the volume and clip to lfnet's box with planes (exact face handling).
        vtk_near: VTK's near clipping distance (``None``: ``min(Δs, near/2)``, aligning VTK's sample lattice
            with lfnet's; lfnet's near/clip plane is applied as a clipping plane either way).

    Returns:
        :class:`VtkResult`.

    Raises:
        ImportError: when vtk is not installed.
        OffscreenUnavailable: when no offscreen OpenGL context can be created.
        ValueError: for a bad step, ``image_source`` or ``vtk_near``.
    """
    idx, step, threads, z_start, near_vtk = _check_arguments(
        volume, tf, camera, views, step, threads, image_source, vtk_near
    )
    t0 = time.perf_counter()
    vtk = import_vtk()
    pipe = _build_pipeline(vtk, volume, tf, camera, step, threads, exact_box)
    setup_ms = 1e3 * (time.perf_counter() - t0)
    images, view_ms, ms_total, source = _render_views(pipe, camera, idx, near_vtk, z_start, warmup, image_source)
    version = vtk["core"].vtkVersion.GetVTKVersion()
    pipe.renderer.RemoveAllViewProps()
    pipe.window.RemoveRenderer(pipe.renderer)
    pipe.window.Finalize()

    return VtkResult(
        rgb=torch.from_numpy(images).permute(0, 3, 1, 2).contiguous(),
        views=idx,
        ms_per_view=float(statistics.median(view_ms)),
        ms_total=ms_total,
        view_ms=view_ms,
        setup_ms=setup_ms,
        threads=threads,
        step=step,
        image_source=source,
        window=pipe.window_name,
        vtk_version=version,
    )
