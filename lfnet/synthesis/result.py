"""What one synthesis returns (:class:`SynthesisResult`), shared by the single- and the multi-reference paths.

A result knows its scene (``camera``, ``tf``, ``volume``, set by :func:`lfnet.synthesis.pipeline.synthesise`) and
does what a user does next: :meth:`~SynthesisResult.save` the files of ``lfnet-synth``, take the
:meth:`~SynthesisResult.views` or the :meth:`~SynthesisResult.quilt` as images, score itself against an exact light
field (:meth:`~SynthesisResult.metrics`) and show itself in Jupyter (``_repr_html_``: the ``viewer.html`` page).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

__all__ = ["FRONT_HEURISTIC", "SynthesisResult"]

#: the heuristic whose depth is the ray's front for the reliability score's transparency term
FRONT_HEURISTIC = "first_hit"


@dataclass
class SynthesisResult:
    """Attributes:
    lightfield: ``[V, 3, H, W]`` synthesised views in [0, 1] (view-index order).
    disparity: ``[1, H, W]`` reference disparity, pixels per grid step.
    reference: ``[3, H, W]`` the ray-cast reference view.
    zbuffer: ``[1, H, W]`` the heuristic's Z-buffer of the reference view.
    warped: ``[V, 3, H, W]`` what the CNN receives: the warp, with the re-cast pixels when ``recast`` is on (the
        same tensor as ``lightfield`` without a model).
    timings: stage → ms (:data:`lfnet.synthesis.timing.TIMING_KEYS`; :func:`lfnet.synthesis.timing.with_total` adds
        ``total``).
    depth_path: ``"zbuffer"`` or ``"linear"`` (see :func:`lfnet.synthesis.disparity.choose_depth_path`).
    recast_pixels: flat indices ``v·H·W + y·W + x`` of the re-cast pixels (empty without re-casting).
    recast_fraction: their share of the non-reference pixels.
    reference_casts: the raw ``(with heuristic [and layers], colour only[, heuristic only])`` ms of the reference
        cast (for medians over calls).
    layers: the reference view's depth layers (:class:`lfnet.render.Layers`) with ``layers > 1``, else ``None``.
    layer_disparity: ``[K, 1, H, W]`` their disparities (unused slots filled), or ``None``.
    reference_render: the reference cast (:class:`lfnet.render.RenderResult`), for ``synthesise(reference=...)``.
    references: the reference views and the rule that chose them (``timings.json["references"]``).
    reference_views: their indices; with several references ``reference``, ``disparity`` and ``zbuffer`` are
        those of the one nearest the grid's centre.
    blend_score: ``[V, H, W]`` with several references: the blended reliability score (the smallest of each
        pixel's candidates; ``None`` with one reference).
    recast_cost: the re-cast stage's cost model (``timings.json["recast_cost"]``): ``score_ms``, ``select_ms``,
        ``prepare_ms``, ``setup_ms``, ``march_ms``, ``rays``, ``samples``, ``bricks``, ``samples_per_ray``
        (:func:`lfnet.synthesis.recast.cast_pixels`); empty without re-casting.
    predicted: the predicted error (:class:`lfnet.synthesis.predicted_error.PredictedError`; its ``to_dict()`` is
        ``timings.json["predicted"]``): the predicted PSNR per view and its mean over the non-reference views;
        ``None`` with ``predict=False``.
    check: the check (:class:`lfnet.synthesis.check.ErrorCheck`; its ``to_dict()`` is ``timings.json["check"]``):
        the PSNR against the exact light field estimated from sampled exact rays, with its 95 % interval; ``None``
        with ``check_rays=0``.
    settings: the :class:`lfnet.synthesis.settings.SynthesisSettings` this light field was synthesised with (after
        a plan: the chosen ones).
    plan: with ``target_psnr`` or ``budget_ms``, the planner's candidates, choice and why
        (``timings.json["plan"]``, :mod:`lfnet.synthesis.planner`); else ``None``.
    camera: the :class:`lfnet.camera.LightFieldCamera` synthesised (its grid and reference view), ``tf`` the
        transfer function and ``volume`` the volume: what :meth:`save`, :meth:`metrics` and the notebook view
        need (``None`` in a result built by hand; :meth:`save` then takes them as arguments).
    """

    lightfield: torch.Tensor
    disparity: torch.Tensor
    reference: torch.Tensor
    zbuffer: torch.Tensor
    warped: torch.Tensor
    timings: dict[str, float] = field(default_factory=dict)
    depth_path: str = "zbuffer"
    recast_pixels: torch.Tensor = field(default_factory=lambda: torch.empty(0, dtype=torch.int64))
    recast_fraction: float = 0.0
    reference_casts: list[tuple[float, ...]] = field(default_factory=list)
    layers: object | None = None
    layer_disparity: torch.Tensor | None = None
    reference_render: object | None = None
    references: dict = field(default_factory=dict)
    reference_views: tuple[int, ...] = ()
    blend_score: torch.Tensor | None = None
    recast_cost: dict = field(default_factory=dict)
    predicted: object | None = None
    check: object | None = None
    settings: object | None = None
    plan: dict | None = None
    camera: object | None = None
    tf: object | None = None
    volume: object | None = field(default=None, repr=False)

    # ------------------------------------------------------------------ what users do next
    def save(
        self,
        directory: str | os.PathLike,
        camera=None,
        *,
        tf=None,
        volume=None,
        ground_truth=None,
        quilt_aspect: float | None = None,
        gif: bool = True,
        display: str | None = None,
    ) -> list[Path]:
        """Write the files ``lfnet-synth`` writes into ``directory`` (created), by the same function
        (:func:`lfnet.synthesis.files.save_synthesis`): ``views.png``, ``reference.png``, ``disparity.png``, the
        quilt ``quilt_qs{C}x{R}a{A}.png``, ``views.gif``, ``viewer.html``, ``lightfield.npz``, ``tf.png``,
        ``timings.json`` (and ``recast_mask.png`` after re-casting).

        Args:
            directory: the output folder.
            camera, tf, volume: the scene (default: this result's own).
            ground_truth: the exact light field (as for :meth:`metrics`): also writes ``groundtruth.png``,
                ``groundtruth.npz`` and ``metrics.json``, as ``exact=true`` does (its ``speedup`` is ``null``: the
                ground truth was not timed here).
            quilt_aspect, gif, display: as ``lfnet-synth``'s options (``display=lkg_portrait``: that device's
                quilt instead of the grid-shaped one; the camera must be its sweep, :func:`lfnet.lkg_camera`).

        Returns:
            The files written.
        """
        from lfnet.synthesis.files import save_synthesis

        camera = self._camera(camera)
        truth = None if ground_truth is None else self._truth(ground_truth, camera)
        return save_synthesis(Path(directory), self, camera, tf=self.tf if tf is None else tf,
                              volume=self.volume if volume is None else volume, ground_truth=truth,
                              quilt_aspect=quilt_aspect, gif=gif, display=display)  # fmt: skip

    def views(self, image: bool = False):
        """The views as ``[V, H, W, 3]`` uint8 (view-index order, ``round(255·x)`` as every PNG of lfnet); with
        ``image=True`` a list of ``V`` ``PIL.Image``."""
        from lfnet.images import quantise

        views = np.ascontiguousarray(quantise(self.lightfield).transpose(0, 2, 3, 1))
        if not image:
            return views
        from PIL import Image

        return [Image.fromarray(v) for v in views]

    def quilt(self, camera=None, image: bool = False):
        """The grid-shaped quilt that :meth:`save` writes: ``[rows·H, cols·W, 3]`` uint8, tile 0 (view 0) at the
        bottom left (:func:`lfnet.lightfield.quilt`); with ``image=True`` a ``PIL.Image``."""
        from lfnet.images import to_uint8
        from lfnet.lightfield import quilt

        camera = self._camera(camera)
        out = to_uint8(quilt(self.lightfield.cpu(), camera.grid, camera.cols, camera.rows))
        if not image:
            return out
        from PIL import Image

        return Image.fromarray(out)

    def metrics(self, ground_truth, camera=None) -> dict:
        """PSNR and SSIM of every view against the exact light field, means without the reference view
        (:func:`lfnet.metrics.lightfield_scores`, the numbers of ``metrics.json``).

        Args:
            ground_truth: a :class:`lfnet.render.RenderResult` of every view (``lfnet.render(volume, tf, camera)``),
                a ``[V, 3, H, W]`` tensor or array in [0, 1], or ``[V, H, W, 3]`` uint8 (``groundtruth.npz``).
            camera: default: the result's own.

        Returns:
            ``{"psnr": {"mean", "std", "n", "per_view", ...}, "ssim": {...}}``.
        """
        from lfnet.metrics import lightfield_scores

        camera = self._camera(camera)
        return lightfield_scores(self.lightfield.cpu(), self._truth(ground_truth, camera), camera.reference_view)

    def _repr_html_(self) -> str:
        """The light field in a Jupyter cell: ``viewer.html`` in a self-contained frame (drag, arrow keys, refocus)."""
        from lfnet.display.viewer import notebook_html

        if self.camera is None:
            return f"<pre>{self!r}</pre>"
        return notebook_html(self.lightfield.cpu(), self.camera.grid, self.disparity.cpu())

    def __repr__(self) -> str:
        V, _, H, W = self.lightfield.shape
        grid = f"{self.camera.rows}×{self.camera.cols}" if self.camera is not None else str(V)
        total = sum(self.timings.values())
        extra = f", re-cast {100 * self.recast_fraction:.2f} %" if self.recast_fraction else ""
        return (f"SynthesisResult({grid} views of {H}×{W} px, reference views {list(self.reference_views)}, "
                f"{total:.1f} ms{extra})")  # fmt: skip

    # ------------------------------------------------------------------ helpers
    def _camera(self, camera):
        camera = self.camera if camera is None else camera
        if camera is None:
            raise ValueError("this result does not know its camera: pass camera=...")
        V, _, H, W = self.lightfield.shape
        if (camera.n_views, camera.height, camera.width) != (V, H, W):
            raise ValueError(f"the camera ({camera.rows}×{camera.cols} views of {camera.height}×{camera.width} px) "
                             f"does not match the light field ({V} views of {H}×{W} px)")  # fmt: skip
        return camera

    def _truth(self, ground_truth, camera) -> torch.Tensor:
        """The exact light field as ``[V, 3, H, W]`` float32 on the CPU."""
        rgb = getattr(ground_truth, "rgb", ground_truth)  # a RenderResult
        if isinstance(rgb, torch.Tensor):
            t = rgb.detach().cpu()
        else:
            t = torch.as_tensor(np.asarray(rgb))
        if t.dtype == torch.uint8:
            t = t.permute(0, 3, 1, 2).float() / 255.0 if t.ndim == 4 and t.shape[-1] == 3 else t.float() / 255.0
        t = t.to(torch.float32)
        expected = (camera.n_views, 3, camera.height, camera.width)
        if tuple(t.shape) != expected:
            raise ValueError(f"the ground truth must be [{', '.join(map(str, expected))}] (or its uint8 "
                             f"[V, H, W, 3]); got {list(t.shape)}")  # fmt: skip
        return t
