"""The marching budget: the most samples a ray can take, and the one-line refusal of a render beyond
``RenderSettings.max_samples_per_ray`` before any ray is marched (``docs/stability.md``).

Every :func:`lfnet.render.render` and :func:`lfnet.render.render_rays` calls :func:`check_marching`; the cost
estimate of a whole run (:mod:`lfnet.stability.cost`) counts its samples with the same :func:`samples_per_ray` and
refuses them with the same message (:func:`check_samples`).
"""

from __future__ import annotations

import math

from lfnet.io.memory import ResourceLimitError  # (defined on the ground floor: load_volume refuses with it too)

from .prepare import default_step

__all__ = ["ResourceLimitError", "check_marching", "check_samples", "grid_steps", "ray_length", "samples_per_ray"]


def ray_length(volume, camera) -> float:
    """The longest distance a ray of ``camera`` can march inside the volume's box and between its planes."""
    diag = math.sqrt(sum(e * e for e in volume.extent))
    corner = math.sqrt(1.0 + camera.tan_half_fov_x**2 + camera.tan_half_fov_y**2)  # ray length per unit eye depth
    if camera.convergence is not None:  # sheared windows reach further off-axis
        shift = camera.baseline * grid_steps(camera) / camera.convergence
        corner = math.sqrt(1.0 + (camera.tan_half_fov_x + shift) ** 2 + (camera.tan_half_fov_y + shift) ** 2)
    start = camera.near if camera.clip_depth is None else max(camera.near, camera.clip_depth)
    return max(0.0, min(diag, (camera.far - start) * corner))


def grid_steps(camera) -> int:
    """The largest view offset from the reference along a grid axis, in grid steps."""
    r0, c0 = camera.reference_index
    return max(r0, camera.rows - 1 - r0, c0, camera.cols - 1 - c0)


def samples_per_ray(volume, camera, step: float) -> int:
    """The most samples a ray can take: :func:`ray_length` / ``step`` (+1), capped at 2⁶² (no overflow)."""
    n = ray_length(volume, camera) / step
    return int(min(n, 2.0**62)) + 1


def check_samples(samples_per_ray: int, rays: int, step: float, voxel: float, max_samples_per_ray: int | None) -> None:
    """Refuse in one line when a ray would take more than ``max_samples_per_ray`` samples (``None``: no limit).

    Args:
        samples_per_ray: the most samples one ray can take; ``rays``: the rays marched in all.
        step: the step in world units; ``voxel``: one voxel (the TF's unit distance) in world units.

    Raises:
        ResourceLimitError: naming the samples per ray, the step and the knobs.
    """
    if max_samples_per_ray is not None and samples_per_ray > max_samples_per_ray:
        least = step * samples_per_ray / max_samples_per_ray
        raise ResourceLimitError(
            f"render.step={step:.3g} world units ({step / voxel:.3g} voxels) needs up to "
            f"{samples_per_ray:.3g} samples per ray ({samples_per_ray * rays:.3g} in all), over the budget "
            f"render.max_samples_per_ray={max_samples_per_ray}: raise render.step (to at least {least:.3g}) or "
            f"render.max_samples_per_ray"
        )


def check_marching(volume, camera, settings) -> None:
    """Refuse a render whose longest ray would take more than ``settings.max_samples_per_ray`` samples (one line).

    Raises:
        ResourceLimitError: naming the samples per ray, the step and the knobs.
    """
    budget = settings.max_samples_per_ray
    if budget is None:
        return
    step = float(settings.step) if settings.step is not None else default_step(volume)
    n = samples_per_ray(volume, camera, step)
    check_samples(n, camera.n_views * camera.height * camera.width, step, volume.unit_distance, budget)
