"""Render settings and the names of the depth heuristics (shared by every marcher backend)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["HEURISTICS", "RenderSettings", "Shading"]

#: Depth heuristics, all computed in the same pass as the colour (DESIGN §3; the paper's §3.1):
#:   first_hit  first sample whose TF opacity exceeds ``first_hit_eps``
#:   threshold  first sample where accumulated opacity ≥ ``threshold`` (Zellmann et al.)
#:   two_layer  depth at accumulated opacity ``two_layer[0]``, overwritten when ``two_layer[1]`` is reached
#:   peak       sample of maximum opacity
#:   gradient   sample of the largest increase of accumulated opacity
#:   expected   opacity-weighted mean eye depth (rays with accumulated opacity < ``expected_min_alpha``: none)
#: Rays that never meet a heuristic report Z_b = 1.0 (the far plane).
#: With pre-integration a "sample" is a slab [t − Δs/2, t + Δs/2]: a level of (accumulated) opacity crossed
#: inside it is located by linear interpolation of the accumulated opacity between its ends (first_hit,
#: threshold, two_layer); peak, gradient and expected put the slab at its sample t.
HEURISTICS = ("first_hit", "threshold", "two_layer", "peak", "gradient", "expected")


@dataclass(frozen=True)
class Shading:
    """Blinn-Phong shading from the intensity gradient (two-sided; samples with a vanishing gradient stay
    unshaded). ``light=None`` is a headlight (light along each ray); otherwise a fixed world direction
    *towards* the light. With pre-integration a slab is shaded where it absorbs its light, and
    ``surface_steps`` regula-falsi steps (one scalar read each) move that point onto the data's own crossing
    (:mod:`lfnet.render.shading`); 0 keeps the linear model's centroid. ``gradient``: the estimator,
    ``"sobel"`` (the default: half the normal error of ``"central"`` differences on sharp edges, measured in
    ``docs/benchmarks.md``) or ``"central"`` (:data:`lfnet.render.shading.GRADIENTS`)."""

    ambient: float = 0.3
    diffuse: float = 0.7
    specular: float = 0.2
    shininess: float = 16.0
    light: tuple[float, float, float] | None = None
    surface_steps: int = 2
    gradient: str = "sobel"

    def __post_init__(self) -> None:
        n = self.surface_steps
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not (0 <= n <= 8):
            raise ValueError(f"surface_steps must be an integer in [0, 8]; got {n!r}")
        if self.gradient not in ("central", "sobel"):
            raise ValueError(f"gradient must be 'central' or 'sobel'; got {self.gradient!r}")


@dataclass(frozen=True)
class RenderSettings:
    """Everything that changes how a ray is marched.

    Args:
        step: sample spacing ``Δs`` in world units; ``None`` = half a voxel (of the longest axis).
        early_termination: stop a ray once its accumulated opacity reaches this (``None`` or ≥ 1: never).
        empty_space_skipping: skip bricks whose intensity range maps to zero opacity under the TF.
        brick_size: brick edge in voxels for the occupancy grid.
        shading: ``None`` (emission–absorption only) or :class:`Shading`.
        background: RGB composited behind the volume.
        lut_size: transfer-function table size.
        first_hit_eps, threshold, two_layer, expected_min_alpha: heuristic parameters (see HEURISTICS).
        dtype: sampling dtype of the torch backend (``"float32"``, ``"float16"``, ``"bfloat16"``,
            ``"float64"``); accumulation is float32 or better.
        memory_budget_mb: the torch backend's working-set budget; rays are processed in chunks within it.
        samples_per_block: samples fetched per ray and iteration by the torch backend.
        preintegrated: integrate the TF along each sample's slab (the scalar assumed linear between the slab's
            ends) instead of applying it to single samples; see :mod:`lfnet.render.preintegration` and the
            measurements in ``docs/benchmarks.md`` that made it the default. ``False`` keeps the paper's (and
            VTK's) point-sampling semantics: use it to compare with VTK or to reproduce the paper.
        preintegration_size: nodes per axis of the 2-D segment table (``N × N`` entries).
        jitter: offset every ray's sample lattice by a random fraction of a step (per view and pixel,
            uniform in ``[0, Δs)``), trading the wood-grain rings of a fixed lattice for noise.
        jitter_seed: seed of those offsets (the same seed gives the same offsets on every backend).
        max_samples_per_ray: the marching budget: a render whose longest ray would take more samples (the ray's
            length in the volume's box / ``step``) is refused before marching (``None``: no limit); see
            :mod:`lfnet.render.budget`.
    """

    step: float | None = None
    early_termination: float | None = 0.99
    empty_space_skipping: bool = True
    brick_size: int = 8
    shading: Shading | None = None
    background: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lut_size: int = 4096
    first_hit_eps: float = 0.01
    threshold: float = 0.8
    two_layer: tuple[float, float] = (0.35, 0.8)
    expected_min_alpha: float = 0.01
    dtype: str = "float32"
    memory_budget_mb: float = 512.0
    samples_per_block: int = 64
    preintegrated: bool = True
    preintegration_size: int = 256
    jitter: bool = False
    jitter_seed: int = 0
    max_samples_per_ray: int | None = 65536

    def __post_init__(self) -> None:
        if self.step is not None and not (math.isfinite(self.step) and self.step > 0):
            raise ValueError(f"step must be a positive number of world units or None; got {self.step}")
        et = self.early_termination
        if et is not None and not (0.0 < et):
            raise ValueError(f"early_termination must be in (0, 1] or None; got {et}")
        if self.brick_size < 1:
            raise ValueError(f"brick_size must be >= 1; got {self.brick_size}")
        if not (0.0 < self.threshold <= 1.0):
            raise ValueError(f"threshold must be in (0, 1]; got {self.threshold}")
        lo, hi = self.two_layer
        if not (0.0 < lo <= hi <= 1.0):
            raise ValueError(f"two_layer thresholds must satisfy 0 < low <= high <= 1; got {self.two_layer}")
        if not (0.0 <= self.first_hit_eps < 1.0):
            raise ValueError(f"first_hit_eps must be in [0, 1); got {self.first_hit_eps}")
        if len(self.background) != 3 or not all(0.0 <= c <= 1.0 for c in self.background):
            raise ValueError(f"background must be an RGB triple in [0, 1]; got {self.background}")
        if self.dtype not in ("float32", "float16", "bfloat16", "float64"):
            raise ValueError(f"dtype must be float32, float16, bfloat16 or float64; got {self.dtype!r}")
        if self.lut_size < 2:
            raise ValueError(f"lut_size must be >= 2; got {self.lut_size}")
        for name in ("preintegrated", "jitter"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be true or false; got {getattr(self, name)!r}")
        size = self.preintegration_size
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or not (2 <= size <= 1024):
            raise ValueError(f"preintegration_size must be an integer in [2, 1024]; got {size!r}")
        seed = self.jitter_seed
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"jitter_seed must be a non-negative integer; got {seed!r}")

        budget = self.max_samples_per_ray
        if budget is not None and (isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 1):
            raise ValueError(f"max_samples_per_ray must be a positive integer or None; got {budget!r}")

    @property
    def termination(self) -> float:
        """The accumulated opacity that stops a ray (2.0 = never)."""
        et = self.early_termination
        return 2.0 if et is None or et >= 1.0 else float(et)
