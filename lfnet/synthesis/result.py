"""What one synthesis returns (:class:`SynthesisResult`), shared by the single- and the multi-reference paths."""

from __future__ import annotations

from dataclasses import dataclass, field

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
    timings: stage → ms (:data:`TIMING_KEYS`; :func:`lfnet.synthesis.timing.with_total` adds ``total``).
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
