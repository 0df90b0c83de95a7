"""What a run will cost, estimated before the work: the memory of its largest buffers and the samples per ray; a
run beyond the limits is refused in one line that names the estimate and the knob that lowers it.

Limits (``docs/stability.md``):
    - memory: ``render.memory_fraction`` (default 0.8) of the memory available when the run starts
      (``MemAvailable`` of ``/proc/meminfo``; where that cannot be read, no memory limit is applied);
    - marching: ``render.max_samples_per_ray`` (:class:`lfnet.render.RenderSettings`, default 65536) samples per
      ray at most — the longest ray through the volume's box divided by the step.

The estimate is a sum of the buffers a run holds (an upper bound of its peak, not a measurement): the volume and
its tables, every cast's per-ray outputs, the light field and its images, and with ``exact=true`` the ray-cast
ground truth together with the float64 temporaries of its PSNR and SSIM. Per-ray and per-pixel byte counts are
the constants below; ``docs/stability.md`` compares the estimate with a measured peak.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

# the marching budget is the renderer's own check (every render makes it); the estimate counts and refuses samples
# the same way, and its refusals are the same error
from lfnet.io.memory import DEFAULT_MEMORY_FRACTION, ResourceLimitError, available_memory, format_bytes
from lfnet.io.memory import check_store_fits as check_volume
from lfnet.render.budget import check_samples as _refuse_samples
from lfnet.render.budget import samples_per_ray
from lfnet.render.prepare import default_step

__all__ = [
    "DEFAULT_MEMORY_FRACTION",
    "Buffer",
    "CostEstimate",
    "ResourceLimitError",
    "available_memory",
    "check_cost",
    "check_samples",
    "check_volume",
    "estimate_synthesis",
    "format_bytes",
    "is_out_of_memory",
    "out_of_memory_message",
]


#: bytes per ray of one cast: RGB and alpha (float32), the eye depth of every heuristic slot (float64, six slots),
#: the Z-buffers handed back (float32, two heuristics) and the sample counter (float64)
CAST_BYTES_PER_RAY = 12 + 4 + 6 * 8 + 2 * 4 + 8
#: bytes per ray and depth layer (front/back eye depth, premultiplied RGBA and the count: float32)
LAYER_BYTES_PER_RAY = 8 * 4
#: copies of the float32 light field alive at once: the warp's output buffer, the result, one image of it (the
#: views grid or the quilt) being written and its uint8 forms
LIGHTFIELD_COPIES = 4
#: bytes per ray of the exact light field: the cast itself plus the float64 temporaries of SSIM and PSNR (the two
#: images, their products, five blurred moments and the intermediate of each separable blur, per channel). With
#: these constants the estimate matched the measured growth of the peak RSS within 3 % (docs/stability.md)
TRUTH_BYTES_PER_RAY = CAST_BYTES_PER_RAY + 3 * 8 * 14


#: the resident memory of an lfnet process before its volume: Python with torch, numba and lfnet imported, the numba
#: kernels loaded (measured: the peak of ``lfnet-synth`` on the 64³ phantom, docs/benchmarks.md "Clinical-size")
PROCESS_BYTES = 750_000_000
#: bytes per voxel a lit float32 volume adds at its peak: ``gradient_volume``'s three float32 components, their stacked
#: copy and a padded copy and output per smoothing pass (measured 60 B/voxel at 512³, docs/benchmarks.md)
DENSE_GRADIENT_BYTES_PER_VOXEL = 60


@dataclass(frozen=True)
class Buffer:
    """One buffer of the estimate: its name, size in bytes and the setting that makes it smaller."""

    name: str
    bytes: int
    knob: str


@dataclass
class CostEstimate:
    """Attributes:
    buffers: the largest buffers of the run.
    samples_per_ray: the most samples one ray can take (the longest ray through the box / the step).
    rays: rays the run marches in all (every cast, every view).
    step: the step in world units; ``voxel``: one voxel (the TF's unit distance) in world units.
    """

    buffers: list[Buffer] = field(default_factory=list)
    samples_per_ray: int = 0
    rays: int = 0
    step: float = 0.0
    voxel: float = 1.0

    @property
    def total_bytes(self) -> int:
        return sum(b.bytes for b in self.buffers)

    @property
    def samples(self) -> int:
        """An upper bound of the samples marched in all (early termination and empty-space skipping take fewer)."""
        return self.samples_per_ray * self.rays

    @property
    def largest(self) -> Buffer:
        return max(self.buffers, key=lambda b: b.bytes)

    def to_dict(self) -> dict:
        """The estimate as recorded in ``timings.json`` (``estimate``)."""
        return {
            "memory_bytes": self.total_bytes,
            "buffers": {b.name: b.bytes for b in self.buffers},
            "samples_per_ray": self.samples_per_ray,
            "samples": self.samples,
            "rays": self.rays,
        }


def estimate_synthesis(
    volume,
    camera,
    settings,
    *,
    exact: bool = False,
    layers: int = 1,
    recast: float = 0.0,
    references: int = 1,
    shading: bool | None = None,
) -> CostEstimate:
    """The memory and marching cost of one ``lfnet-synth`` run (two synthesis calls, each casting the reference
    twice; with ``exact`` the ground truth twice, a warm-up and the timed cast).

    Args:
        volume, camera, settings: the scene and :class:`lfnet.render.RenderSettings`.
        exact: also ray-cast every view (``exact=true``).
        layers: depth layers per reference ray.
        recast: the fraction of pixels re-cast (``"auto"`` counts as 1).
        references: reference views cast.
    """
    step = float(settings.step) if settings.step is not None else default_step(volume)
    D, H, W = volume.shape
    V, h, w = camera.n_views, camera.height, camera.width
    px, shaded = h * w, settings.shading is not None if shading is None else shading
    size = f"camera.width × camera.height ({w}×{h})"
    grid = f"{size} or camera.rows × camera.cols ({camera.rows}×{camera.cols})"
    if getattr(volume, "compact", False):  # uint16 levels; the gradient is computed at the sample, never stored
        voxels, knob = volume.store.nbytes, "volume.downsample=2 (8× fewer voxels)"
    else:  # float32 and, lit, the gradient volume's transient peak (gradient_volume's full-size float32 parts)
        voxels = D * H * W * (4 + (DENSE_GRADIENT_BYTES_PER_VOXEL if shaded else 0))
        knob = "a smaller volume (volume.shape)" + (" or render.shading=false" if shaded else "")
    tables = 4 * settings.preintegration_size**2 * 4 + 4 * settings.lut_size * 4
    buffers = [
        Buffer("process", PROCESS_BYTES, "nothing (the interpreter with torch and numba loaded)"),
        Buffer("volume tables", voxels + tables, knob),
        Buffer(
            "reference casts",
            references * px * (CAST_BYTES_PER_RAY + (layers - 1) * LAYER_BYTES_PER_RAY),
            size + (" or fewer layers" if layers > 1 else ""),
        ),
        Buffer("light field", LIGHTFIELD_COPIES * V * 3 * px * 4, grid),
    ]
    rays = 4 * references * px
    if recast:
        n = int(math.ceil(float(recast) * (V - 1) * px))
        buffers.append(Buffer("re-cast rays", n * (8 + 12 + 4), "a smaller recast fraction"))
        rays += 2 * n
    if exact:
        buffers.append(Buffer("ground truth", V * px * TRUTH_BYTES_PER_RAY, f"exact=false or {grid}"))
        rays += 2 * V * px
    return CostEstimate(buffers, samples_per_ray(volume, camera, step), rays, step, volume.unit_distance)


def check_cost(
    est: CostEstimate,
    max_samples_per_ray: int | None = None,
    memory_fraction: float = DEFAULT_MEMORY_FRACTION,
    available: int | None = None,
) -> None:
    """Refuse ``est`` in one line when it exceeds a limit.

    Args:
        max_samples_per_ray: the marching budget (``render.max_samples_per_ray``; ``None``: no limit).
        memory_fraction: the share of the available memory the run may use (``render.memory_fraction``).
        available: available bytes (default: :func:`available_memory`; ``None`` there: no memory limit).

    Raises:
        ResourceLimitError: naming the estimate and the setting that lowers it.
    """
    if not (0.0 < memory_fraction <= 1.0):
        raise ValueError(f"render.memory_fraction must be in (0, 1]; got {memory_fraction}")
    check_samples(est, max_samples_per_ray)
    available = available_memory() if available is None else available
    if available is None:
        return
    limit = memory_fraction * available
    # the process is resident already (MemAvailable has counted it): what is left to allocate is the rest
    if est.total_bytes - sum(b.bytes for b in est.buffers if b.name == "process") > limit:
        big = est.largest
        raise ResourceLimitError(
            f"this run needs about {format_bytes(est.total_bytes)} of memory ({big.name} {format_bytes(big.bytes)}), "
            f"over {100 * memory_fraction:.0f} % of the {format_bytes(available)} available "
            f"(render.memory_fraction={memory_fraction:g}): lower {big.knob}"
        )


def check_samples(est: CostEstimate, max_samples_per_ray: int | None) -> None:
    """Refuse ``est`` in one line when a ray would take more than ``max_samples_per_ray`` samples
    (:func:`lfnet.render.budget.check_samples`, the message every render's own check gives)."""
    _refuse_samples(est.samples_per_ray, est.rays, est.step, est.voxel, max_samples_per_ray)


_OOM_TEXT = ("not enough memory", "defaultcpuallocator", "out of memory", "cannot allocate memory",
             "failed to allocate")  # fmt: skip


def is_out_of_memory(exc: BaseException) -> bool:
    """Whether ``exc`` is an allocator's failure (``MemoryError``, torch's CPU/CUDA out-of-memory ``RuntimeError``,
    numpy's ``_ArrayMemoryError``)."""
    if isinstance(exc, MemoryError):
        return True
    return isinstance(exc, RuntimeError) and any(t in str(exc).lower() for t in _OOM_TEXT)


def out_of_memory_message(exc: BaseException) -> str:
    """One line for an allocator's failure: what was asked for (when it says) and what to lower.

    >>> exc = RuntimeError("DefaultCPUAllocator: not enough memory: you tried to allocate 8400000000000 bytes.")
    >>> out_of_memory_message(exc)[:40]
    'out of memory (an allocation of 8.4 TB):'
    """
    text = " ".join(str(exc).split())
    asked = ""
    n_bytes = re.search(r"(\d+) bytes", text)
    sized = re.search(r"([0-9.]+ ?[KMGTP]i?B)\b", text)
    if n_bytes:
        asked = f" (an allocation of {format_bytes(int(n_bytes.group(1)))})"
    elif sized:
        asked = f" (an allocation of {sized.group(1)})"
    return (
        f"out of memory{asked}: lower camera.width × camera.height, camera.rows × camera.cols or the volume size, "
        f"or set exact=false ({type(exc).__name__})"
    )
