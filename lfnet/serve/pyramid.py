"""The volumes ``lfnet-serve`` shows of an OME-Zarr pyramid (issue #37): a coarse level, always resident, and the
finer level of the region in view when the user holds still.

:class:`PyramidSource` holds the open pyramid (its levels and its cache of decoded chunks), the **coarse** level read
whole — the coarsest whose voxel projects to at most one pixel of the configured views at the drag resolution
(``drag_scale``), so the first frame comes fast and every drag frame has it at hand — and a small cache of **finer
region** volumes, least recently used first out, keyed by ``(level, region)``.

:meth:`PyramidSource.volume_for` answers a camera and a stage:

- ``"drag"`` (input that keeps coming: the client warp's drag-level reference frames, the server warp's warp
  frames): the coarse level;
- ``"still"`` (after ``refine_after_ms`` of quiet: the full reference, refined and exact frames): the level its views
  need (:func:`lfnet.io.lod.choose_level` for the full camera) within their frusta (:func:`lfnet.io.lod.view_region`),
  when that is finer than the coarse level and fits the memory left; else the coarse level. A cached region of the
  same level that holds the region in view is used as it is (holding still at one pose, or a small move inside the
  margin, reads nothing); otherwise the region is read through the pyramid's chunk cache.

Memory (``volume.memory_budget``, as :func:`lfnet.io.lod.read_level` counts it): the chunk cache takes a quarter of
the budget; the coarse level, read whole, with its decoded voxels must fit another quarter; a finer region is read
only when its held voxels (2 bytes a voxel as 16-bit levels, 4 as float32) and its decoded voxels (the file's type),
with the coarse level and the regions kept, fit what the chunk cache leaves — older regions are dropped first. The
gradients and occupancy grids a render prepares on a volume are not counted (as for ``lfnet-synth``).

Every level shares the pyramid's world frame and opacity unit (``Volume.meta["frame"]``,
:func:`lfnet.io.lod.region_frame`): a region sits where it sits in the whole volume and a picture from any level is
as bright as from another. Regions are mapped through the coarse level's intensity mapping, as every level is.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from pathlib import Path

import numpy as np

from lfnet.io.lod import choose_level, region_frame, view_region
from lfnet.io.voxels import COMPACT_MIN_VOXELS
from lfnet.volume import MODALITIES, Volume, _from_raw, load_volume

__all__ = ["STAGES", "PyramidSource"]

#: what :meth:`PyramidSource.volume_for` answers: input that keeps coming, and a view held still
STAGES = ("drag", "still")


def _held_per_voxel(compact, voxels: int) -> int:
    """Bytes a voxel a :class:`Volume` of ``voxels`` holds: 16-bit levels or float32 (``volume.compact``)."""
    return 2 if compact is True or (compact == "auto" and voxels > COMPACT_MIN_VOXELS) else 4


def _contains(outer, inner) -> bool:
    return all(a <= c and d <= b for (a, b), (c, d) in zip(outer, inner))


class PyramidSource:
    """An open OME-Zarr pyramid for :class:`lfnet.serve.scene.LiveScene` (module docstring).

    Args:
        coarse: the coarse level, read whole by :func:`lfnet.volume.load_volume` (it carries the open pyramid).
        budget: ``volume.memory_budget`` in bytes.
        compact: ``volume.compact`` for the regions (``"auto"``, ``True``, ``False``).
        keep: finer regions kept at most (fewer when the budget is short).

    Attributes:
        reads: finer regions read so far; ``hits``: still views served by a region already held.
    """

    def __init__(self, coarse: Volume, budget: int, compact="auto", keep: int = 2) -> None:
        if "pyramid" not in coarse.meta or "_pyramid" not in coarse.__dict__:
            raise ValueError("PyramidSource needs a level of an OME-Zarr pyramid read by lfnet.volume.load_volume")
        self.coarse = coarse
        self.pyramid = coarse.__dict__["_pyramid"]
        self.level = int(coarse.meta["pyramid"]["level"])
        self.budget = int(budget)
        self.compact = compact
        self.keep = max(1, int(keep))
        self.reads = 0
        self.hits = 0
        self.read_ms: list[float] = []
        self._regions: OrderedDict[tuple, Volume] = OrderedDict()

    @classmethod
    def open(cls, path, camera, *, drag_scale: float = 0.5, memory_budget=None, compact="auto", name=None,
             normalise: bool = True, percentiles=(0.5, 99.5), intensity="auto",
             keep: int = 2) -> PyramidSource:  # fmt: skip
        """Open the pyramid at ``path`` and read its coarse level whole: the coarsest whose voxel is at most one pixel
        of ``camera``'s views at ``drag_scale`` of their resolution, among those whose whole level (held and decoded)
        fits a quarter of the budget (the coarsest when none does; :func:`lfnet.io.lod.read_level` refuses a budget
        the coarsest does not fit)."""
        from lfnet.io.memory import default_memory_budget
        from lfnet.io.ome_zarr.read import open_pyramid, parse_bytes

        budget = parse_bytes(memory_budget) or default_memory_budget()
        pyr = open_pyramid(path)  # (the metadata only, to choose the level)
        drag = camera.with_(**{k: max(8, round(getattr(camera, k) * drag_scale)) for k in ("width", "height")})

        def fits(k):
            lv = pyr.levels[k]
            n = int(np.prod(lv.shape))
            return n * (_held_per_voxel(compact, n) + lv.dtype.itemsize) <= budget // 4

        level = choose_level(pyr, drag, fits)
        coarse = load_volume(Path(path), level=level, memory_budget=budget, compact=compact, name=name,
                             normalise=normalise, percentiles=percentiles, intensity=intensity)  # fmt: skip
        return cls(coarse, budget, compact=compact, keep=keep)

    # ------------------------------------------------------------------ memory
    @staticmethod
    def _held(vol: Volume) -> int:
        return int(vol.store.nbytes) if vol.compact else 4 * int(np.prod(vol.shape))

    def held_bytes(self) -> int:
        """The voxels held: the coarse level and the finer regions kept (the chunk cache apart)."""
        return self._held(self.coarse) + sum(self._held(v) for v in self._regions.values())

    def _room(self) -> int:
        """Bytes a finer region may take, held and decoded, with nothing else kept but the coarse level."""
        return self.budget - self.pyramid.cache.limit - self._held(self.coarse)

    def _need(self, level: int, region) -> int:
        n = int(np.prod([b - a for a, b in region]))
        return n * (_held_per_voxel(self.compact, n) + self.pyramid.levels[level].dtype.itemsize)

    # ------------------------------------------------------------------ the volume of a view
    def choose(self, camera) -> tuple[int, list[list[int]]]:
        """``(level, region)`` a still view of ``camera`` is shown at (module docstring); ``(coarse level, its whole)``
        when nothing finer is needed or fits."""
        room, pyr = self._room(), self.pyramid
        level = choose_level(pyr, camera, lambda k: self._need(k, view_region(pyr, k, camera)) <= room)
        if level >= self.level:
            return self.level, [[0, n] for n in self.coarse.shape]
        return level, view_region(self.pyramid, level, camera)

    def volume_for(self, camera, stage: str) -> Volume:
        """The volume a frame of ``camera`` at ``stage`` (``"drag"`` or ``"still"``) is cast from."""
        if stage not in STAGES:
            raise ValueError(f"stage must be one of {STAGES}; got {stage!r}")
        if stage == "drag":
            return self.coarse
        level, region = self.choose(camera)
        if level == self.level:
            return self.coarse
        for key, vol in self._regions.items():
            if key[0] == level and _contains(key[1], region):
                self._regions.move_to_end(key)
                self.hits += 1
                return vol
        need = self._need(level, region)
        while self._regions and (len(self._regions) >= self.keep or
                                 need + sum(self._held(v) for v in self._regions.values()) > self._room()):  # fmt: skip
            self._regions.popitem(last=False)  # least recently used first
        vol = self._read(level, region)
        self._regions[(level, tuple(tuple(r) for r in region))] = vol
        return vol

    def _read(self, level: int, region) -> Volume:
        """``region`` of ``level`` as a :class:`Volume` mapped like the coarse level, placed in the pyramid's frame."""
        t0 = time.perf_counter()
        pyr, coarse = self.pyramid, self.coarse
        raw = pyr.read(level, region)
        info = coarse.meta["pyramid"]
        meta = {"path": coarse.meta.get("path", str(pyr.path)), "frame": region_frame(pyr, level, region),
                "pyramid": {**info, "level": level, "region": [list(r) for r in region],
                            "bytes_read": pyr.cache.bytes_read, "cache_hits": pyr.cache.hits,
                            "pinned": False}}  # fmt: skip
        modality = coarse.meta.get("modality")
        vol = _from_raw(raw, pyr.levels[level].spacing, coarse.name, meta,
                        hint=modality if modality in MODALITIES else None, keep=None, normalise=True,
                        percentiles=None, intensity=coarse.meta["intensity"], where=f"{pyr.path}: ",
                        compact=self.compact)  # fmt: skip
        vol.__dict__["_pyramid"] = pyr
        ms = 1e3 * (time.perf_counter() - t0)
        vol.meta["load_ms"] = ms
        self.reads += 1
        self.read_ms.append(ms)
        return vol
