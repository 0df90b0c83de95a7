"""Light-field synthesis: ray-cast one view with a depth heuristic, convert depth to disparity, backward-warp
to every view, optionally add a CNN residual (the paper's Fig. 1).

Every stage is timed with device synchronisation, under the names of DESIGN §4: ``render_reference``,
``depth_heuristic``, ``disparity``, ``warp``, ``cnn`` (ms), plus ``full_render`` when the exact light field is
ray-cast for comparison.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import torch

from lfnet.camera import LightFieldCamera
from lfnet.disparity import choose_depth_path, eye_to_disparity, zbuffer_to_disparity
from lfnet.render import HEURISTICS, RenderSettings, render
from lfnet.transfer import TransferFunction
from lfnet.volume import Volume
from lfnet.warp import warp_light_field

__all__ = ["SynthesisResult", "Timer", "synthesise"]

TIMING_KEYS = ("render_reference", "depth_heuristic", "disparity", "warp", "cnn")


class Timer:
    """Collects wall-clock stage times in ms, synchronising the device around each stage."""

    def __init__(self, device: torch.device | str = "cpu") -> None:
        self.device = torch.device(device)
        self.ms: dict[str, float] = {}

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    @contextmanager
    def __call__(self, name: str):
        self._sync()
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self._sync()
            self.ms[name] = self.ms.get(name, 0.0) + 1e3 * (time.perf_counter() - t0)


@dataclass
class SynthesisResult:
    """Attributes:
    lightfield: ``[V, 3, H, W]`` synthesised views in [0, 1] (view-index order).
    disparity: ``[1, H, W]`` reference disparity, pixels per grid step.
    reference: ``[3, H, W]`` the ray-cast reference view.
    zbuffer: ``[1, H, W]`` the heuristic's Z-buffer of the reference view.
    warped: ``[V, 3, H, W]`` the warp before the CNN (the same tensor as ``lightfield`` without a model).
    timings: stage → ms (see :data:`TIMING_KEYS`).
    depth_path: ``"zbuffer"`` or ``"linear"`` (see :func:`lfnet.disparity.choose_depth_path`).
    """

    lightfield: torch.Tensor
    disparity: torch.Tensor
    reference: torch.Tensor
    zbuffer: torch.Tensor
    warped: torch.Tensor
    timings: dict[str, float] = field(default_factory=dict)
    depth_path: str = "zbuffer"


def synthesise(
    volume: Volume,
    tf: TransferFunction,
    camera: LightFieldCamera,
    heuristic: str = "two_layer",
    model: torch.nn.Module | None = None,
    *,
    settings: RenderSettings | None = None,
    refine_steps: int = 0,
    depth_path: str = "auto",
    device: torch.device | str | None = None,
    render_backend: str = "auto",
    warp_backend: str = "auto",
    warp_out: torch.Tensor | None = None,
) -> SynthesisResult:
    """Synthesise the light field of ``camera`` from one ray-cast reference view.

    Args:
        volume, tf, camera: the scene (see :func:`lfnet.render.render`).
        heuristic: the depth heuristic (one of :data:`lfnet.render.HEURISTICS`).
        model: an optional residual network (``lfnet.models``): ``out = clamp(warped + model(warped, d), 0, 1)``.
        settings: render settings for the reference view.
        refine_steps: fixed-point refinement steps of the warp (0: the paper's single read).
        depth_path: ``"zbuffer"`` (the paper's eqs. 1–3), ``"linear"`` (eye depth straight from the marcher) or
            ``"auto"`` (Z-buffer unless its float32 precision would cost more than 0.05 px; then warn and
            use linear depth).
        device: where to run (default: the volume's device).
        warp_out: a preallocated ``[1, V, 3, H, W]`` buffer for the CPU warp (interactive use).
    """
    if heuristic not in HEURISTICS:
        raise ValueError(f"unknown depth heuristic {heuristic!r}; known: {', '.join(HEURISTICS)}")
    if depth_path not in ("auto", "zbuffer", "linear"):
        raise ValueError(f"depth_path must be 'auto', 'zbuffer' or 'linear'; got {depth_path!r}")
    device = torch.device(device) if device is not None else volume.data.device
    timer = Timer(device)
    path = choose_depth_path(camera, torch.float32) if depth_path == "auto" else depth_path
    with timer("render_reference"):
        ref = render(volume, tf, camera, views="reference", heuristics=(heuristic,), settings=settings,
                     backend=render_backend, device=device, return_eye_depth=path == "linear")  # fmt: skip
    # the heuristic is evaluated inside the marching loop; what remains is reading out its Z-buffer
    with timer("depth_heuristic"):
        zb = ref.depth[heuristic][0]  # [1, H, W]
        z_lin = ref.eye_depth.get(heuristic)
    with timer("disparity"):
        if path == "linear":
            disparity = eye_to_disparity(z_lin[0].to(torch.float32), camera)
        else:
            disparity = zbuffer_to_disparity(zb, camera)
        disparity = disparity.to(torch.float32)
    with timer("warp"):
        warped = warp_light_field(ref.rgb[0][None], disparity[None], grid=camera.grid,
                                  ref_index=camera.reference_index, refine_steps=refine_steps,
                                  backend=warp_backend, out=warp_out)[0]  # fmt: skip
    out = warped
    timer.ms["cnn"] = 0.0
    if model is not None:
        from lfnet.models import apply_residual

        with timer("cnn"), torch.no_grad():
            model_device = next((p.device for p in model.parameters()), device)
            w = warped[None].to(model_device)
            residual = model(w, disparity[None].to(model_device))
            out = apply_residual(w, residual)[0].to(device)
    return SynthesisResult(
        lightfield=out,
        disparity=disparity,
        reference=ref.rgb[0],
        zbuffer=zb,
        warped=warped,
        timings={k: timer.ms.get(k, 0.0) for k in TIMING_KEYS},
        depth_path=path,
    )
