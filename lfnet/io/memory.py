"""Memory limits the low floors need (issue #31): how much memory is available, a byte count for messages, the
error every refusal raises, and the check that refuses a volume file whose compact store would not fit before a voxel
is read (:func:`check_store_fits`, called by :func:`lfnet.volume.load_volume`). :mod:`lfnet.stability.cost` builds
the run's whole estimate on these; :mod:`lfnet.render.budget` re-exports the error."""

from __future__ import annotations

import os

import numpy as np

__all__ = [
    "DEFAULT_MEMORY_FRACTION",
    "ResourceLimitError",
    "available_memory",
    "check_store_fits",
    "default_memory_budget",
    "format_bytes",
    "proc_kib_field",
]

#: the share of the available memory a run may use (``render.memory_fraction``)
DEFAULT_MEMORY_FRACTION = 0.8


class ResourceLimitError(ValueError):
    """A run refused before the work because its estimate exceeds a limit; the message is one line."""


def format_bytes(n: float) -> str:
    """Bytes in decimal units.

    >>> format_bytes(8.4e12), format_bytes(2048), format_bytes(12)
    ('8.4 TB', '2.0 kB', '12 B')
    """
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{int(n)} B"


def proc_kib_field(path: str, key: str) -> int | None:
    """Bytes of a ``key: N kB`` line of a ``/proc`` file (``/proc/meminfo``, ``/proc/self/status``), or ``None``."""
    try:
        with open(path) as f:
            for line in f:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation now (``MemAvailable``), or ``None`` when unknown."""
    avail = proc_kib_field("/proc/meminfo", "MemAvailable")
    if avail is not None:
        return avail
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def default_memory_budget() -> int:
    """``volume.memory_budget``'s default: a quarter of the available memory, at most 2 GB (1 GB when unknown)."""
    avail = available_memory()
    return int(min(2e9, 0.25 * avail)) if avail else int(1e9)


def check_store_fits(shape, downsample: int = 1, where: str = "", memory_fraction: float = DEFAULT_MEMORY_FRACTION,
                 available: int | None = None) -> None:  # fmt: skip
    """Refuse, before any voxel is read, a volume whose compact store (2 bytes a voxel, :mod:`lfnet.io.store`) would
    not fit in ``memory_fraction`` of the available memory, in one line naming ``volume.downsample``.

    Raises:
        ResourceLimitError: naming the size, the memory and the knob.
    """
    f = max(1, int(downsample))
    voxels = int(np.prod([n // f for n in shape]))
    need = 2 * voxels  # (the process itself is resident already: MemAvailable has counted it)
    available = available_memory() if available is None else available
    if available is None or need <= memory_fraction * available:
        return
    fits = next((k for k in (2, 3, 4, 6, 8) if k > f and 2 * int(np.prod([n // k for n in shape]))
                 <= memory_fraction * available), None)  # fmt: skip
    hint = f"volume.downsample={fits} ({fits**3}× fewer voxels)" if fits else "a smaller crop of the file"
    raise ResourceLimitError(
        f"{where}this {'×'.join(str(n) for n in shape)} volume needs about {format_bytes(need)} of memory held as "
        f"16-bit levels{f' at volume.downsample={f}' if f > 1 else ''}, over {100 * memory_fraction:.0f} % of the "
        f"{format_bytes(available)} available: lower it with {hint}"
    )
