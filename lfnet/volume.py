"""Scalar volumes: the :class:`Volume` type and how one is made (:func:`load_volume`, ``Volume.from_array``).

The file readers (:mod:`lfnet.io.readers`), the mapping of raw voxels to [0, 1] (:mod:`lfnet.io.voxels`,
:mod:`lfnet.io.intensity`) and the reading of an OME-Zarr pyramid's level (:func:`lfnet.io.lod.read_level`) live in
:mod:`lfnet.io`; this module wraps what they return.

Convention (see ``docs/conventions.md``):
    A volume's array has axes ``(D, H, W)`` which map to world ``(z, y, x)``. Its box spans the first to the
    last voxel centre (as VTK and ``grid_sample(align_corners=True)`` do), is centred at the origin and scaled
    so that its longest physical side is 1. World ``+y`` is *up* (a head's vertex), ``+z`` points towards a
    viewer looking at the face (anterior), ``+x`` is the subject's left (so the default camera, which sits on
    ``+z`` looking down ``-z``, sees the face the right way round).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

# the file readers (issue #37) and the mapping of raw voxels (issue #39) live in lfnet.io; their old names here stay
# importable
from lfnet.io.intensity import normalise_intensity
from lfnet.io.lod import read_level
from lfnet.io.memory import default_memory_budget  # noqa: F401
from lfnet.io.readers import DICOM_SUFFIXES, SUPPORTED_SUFFIXES, read_raw  # noqa: F401
from lfnet.io.readers import nibabel_world as _nibabel_world
from lfnet.io.readers import nrrd_mapped as _nrrd_mapped  # noqa: F401
from lfnet.io.readers import pyvista_world as _pyvista_world
from lfnet.io.readers import read_metaimage as _read_metaimage  # noqa: F401
from lfnet.io.readers import read_npy as _read_npy  # noqa: F401
from lfnet.io.readers import suffix as _suffix
from lfnet.io.store import VolumeStore
from lfnet.io.voxels import COMPACT_MIN_VOXELS, map_voxels, replace_nonfinite

__all__ = ["COMPACT_MIN_VOXELS", "MODALITIES", "SUPPORTED_SUFFIXES", "Volume", "load_volume", "normalise_intensity",
           "replace_nonfinite"]  # fmt: skip


@dataclass(eq=False)
class Volume:
    """A scalar volume with intensities in [0, 1].

    Args:
        data: ``D×H×W`` array or tensor, already normalised to [0, 1] (use :func:`normalise_intensity`).
        spacing: voxel spacing ``(sz, sy, sx)`` in any physical unit, one per array axis.
        name: a label used in file names and manifests.
        meta: provenance filled by :func:`load_volume` — ``path``, ``modality`` (``"CT"``, ``"MR"``, ...,
            ``"unknown"``), ``modality_reason``, ``intensity`` (the :class:`~lfnet.io.intensity.IntensityMapping`
            that produced ``data``) and, for DICOM, ``series_uid``, ``series_description``, ``padding_voxels``,
            ``resampled``. Empty for volumes built in code.

    Raises:
        ValueError: for a non-3-D array, an axis shorter than 2 voxels, NaN/inf voxels, values outside
            [0, 1] or a non-positive spacing.

    >>> v = Volume(np.zeros((4, 5, 6), np.float32), spacing=(2.0, 1.0, 1.0))
    >>> v.shape, v.extent
    ((4, 5, 6), (1.0, 0.666666666667, 0.833333333333))
    """

    data: torch.Tensor
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0)
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        arr = self.data
        if not isinstance(arr, torch.Tensor):
            arr = torch.as_tensor(np.asarray(arr))
        if arr.ndim != 3:
            raise ValueError(f"Volume data must be 3-D (D, H, W); got shape {tuple(arr.shape)}")
        if min(arr.shape) < 2:
            raise ValueError(f"Volume must have at least 2 voxels along every axis; got shape {tuple(arr.shape)}")
        if arr.dtype.is_complex or arr.dtype == torch.bool:
            raise ValueError(f"Volume data must be real-valued; got dtype {arr.dtype}")
        arr = arr.to(torch.float32)
        if not torch.isfinite(arr).all():
            n_bad = int((~torch.isfinite(arr)).sum())
            raise ValueError(f"Volume data contains {n_bad} NaN or infinite voxels")
        lo, hi = float(arr.min()), float(arr.max())
        if lo < 0.0 or hi > 1.0:
            raise ValueError(
                f"Volume data must lie in [0, 1] (got [{lo:.4g}, {hi:.4g}]); "
                "normalise it first with lfnet.volume.normalise_intensity"
            )
        spacing = tuple(float(s) for s in self.spacing)
        if len(spacing) != 3 or not all(np.isfinite(s) and s > 0 for s in spacing):
            raise ValueError(f"spacing must be three positive numbers; got {self.spacing}")
        self.data = arr.contiguous()
        self.spacing = spacing  # type: ignore[assignment]

    # ------------------------------------------------------------------ compact volumes (lfnet.io.store)
    @classmethod
    def from_store(cls, store: VolumeStore, spacing=(1.0, 1.0, 1.0), name: str = "", meta: dict | None = None):
        """A volume held as 16-bit levels (:class:`~lfnet.io.store.VolumeStore`, on the CPU): the marchers read the
        levels; ``data`` (a float32 copy, 4 bytes a voxel) is built only when something asks for it."""
        vol = cls.__new__(cls)
        vol.spacing = _check_spacing(spacing)
        vol.name, vol.meta, vol.store = name, dict(meta or {}), store
        return vol

    def __getattr__(self, key: str):
        # ``data`` of a compact volume: the float32 intensities, built on first use (and kept; see ``device``,
        # ``histogram`` and ``value_range`` for what needs no copy)
        if key == "data" and self.__dict__.get("store") is not None:
            self.__dict__["data"] = torch.from_numpy(self.store.floats())
            return self.__dict__["data"]
        if key == "store":
            return None
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {key!r}")

    @property
    def compact(self) -> bool:
        """Whether the voxels are held as 16-bit levels (``store``) rather than float32 ``data``."""
        return self.store is not None

    @property
    def device(self) -> torch.device:
        return torch.device("cpu") if self.compact else self.data.device

    def value_range(self) -> tuple[float, float]:
        """The smallest and largest intensity (no copy of a compact volume)."""
        if self.compact:
            return self.store.value_range()
        return float(self.data.min()), float(self.data.max())

    def histogram(self, bins: int = 128) -> np.ndarray:
        """Voxels per bin of ``bins`` equal bins of [0, 1] (from a compact volume's level counts: no pass)."""
        if self.compact:
            return self.store.histogram(bins)
        values = self.data.detach().cpu().numpy().reshape(-1)
        return np.histogram(values, bins=bins, range=(0.0, 1.0))[0].astype(np.int64)

    @property
    def shape(self) -> tuple[int, int, int]:
        if self.compact:
            return self.store.shape
        return tuple(int(s) for s in self.data.shape)  # type: ignore[return-value]

    @property
    def physical_size(self) -> tuple[float, float, float]:
        """Physical length ``(z, y, x)`` from the first to the last voxel centre."""
        return tuple((n - 1) * s for n, s in zip(self.shape, self.spacing))  # type: ignore[return-value]

    @property
    def world_scale(self) -> float:
        """World units per physical unit: the longest side becomes 1 (a level or region of an OME-Zarr pyramid: the
        pyramid's finest level's longest side, ``meta["frame"]``)."""
        frame = self.meta.get("frame")
        return float(frame["world_scale"]) if frame else 1.0 / max(self.physical_size)

    @property
    def extent(self) -> tuple[float, float, float]:
        """World-space side lengths ``(z, y, x)`` of the volume box (the longest is 1)."""
        s = self.world_scale
        return tuple(round(p * s, 12) for p in self.physical_size)  # type: ignore[return-value]

    @property
    def centre(self) -> tuple[float, float, float]:
        """World position ``(z, y, x)`` of the box's centre: the origin, except for a region of an OME-Zarr pyramid,
        which sits where it sits in the whole volume (:mod:`lfnet.io.lod`)."""
        frame = self.meta.get("frame")
        return tuple(float(c) for c in frame["centre"]) if frame else (0.0, 0.0, 0.0)  # type: ignore[return-value]

    @property
    def unit_distance(self) -> float:
        """The transfer function's opacity unit in world units: one voxel spacing along the longest axis (of a
        pyramid's finest level, whichever level is held: the picture's opacity does not change with the level)."""
        frame = self.meta.get("frame")
        if frame:
            return float(frame["unit_distance"])
        longest = int(np.argmax(self.physical_size))
        return self.spacing[longest] * self.world_scale

    @property
    def sample_unit(self) -> float:
        """One voxel spacing of the voxels held, along the longest axis, in world units: the default step is half of
        it (equal to :attr:`unit_distance` but for a coarser level of a pyramid)."""
        longest = int(np.argmax(self.physical_size))
        return self.spacing[longest] * self.world_scale

    @property
    def voxel_size_world(self) -> tuple[float, float, float]:
        """World size of one voxel step along ``(z, y, x)``."""
        s = self.world_scale
        return tuple(sp * s for sp in self.spacing)  # type: ignore[return-value]

    def to(self, device: torch.device | str) -> Volume:
        if self.compact and torch.device(device).type == "cpu":  # the levels stay where they are: no copy
            vol = Volume.from_store(self.store, self.spacing, self.name, self.meta)
            return vol
        return Volume(self.data.to(device), self.spacing, self.name, dict(self.meta))

    def numpy(self) -> np.ndarray:
        return self.data.detach().cpu().numpy()

    def __repr__(self) -> str:
        held = ", compact" if self.compact else ""
        return f"Volume(name={self.name!r}, shape={self.shape}, spacing={self.spacing}{held})"

    # ------------------------------------------------------------------ what users already hold
    @classmethod
    def from_array(
        cls,
        array,
        spacing=None,
        modality: str | None = None,
        name: str = "",
        normalise: bool = True,
        *,
        percentiles: tuple[float, float] | None = (0.5, 99.5),
        intensity="auto",
    ) -> Volume:
        """Wrap raw voxels as a :class:`Volume`, mapped to [0, 1] as :func:`load_volume` maps a file's.

        Args:
            array: a ``D×H×W`` numpy array or torch tensor (any real dtype; a tensor keeps its device) indexed
                ``[z, y, x]`` in lfnet's world axes (``y`` up, ``z`` towards the default camera, ``x`` to its
                right; index 0 at the low end); or a nibabel image (:meth:`from_nibabel`) or a
                ``pyvista.ImageData`` (:meth:`from_pyvista`), which carry their own spacing and orientation.
            spacing: voxel spacing ``(sz, sy, sx)`` along the array axes, or one number for all three (default 1).
            modality: ``"CT"`` (raw values are HU: the fixed CT window), ``"MR"`` (robust percentiles) or
                ``None``: detected from the values (:func:`lfnet.io.intensity.detect_modality`).
            name: the volume's label.
            normalise: map the values to [0, 1]; ``False``: they must already lie there (mapping ``identity``).
            percentiles, intensity: as for :func:`load_volume`.

        Returns:
            The volume on the array's device; ``meta`` holds ``modality``, ``modality_reason`` and ``intensity``
            as for a file (and ``nonfinite_voxels`` when NaN/Inf voxels were replaced by background).

        Raises:
            ValueError: in one line, for a non-3-D array (a 2-D image, a stack of channels), an axis shorter than 2,
                a non-real dtype, a spacing that is not three finite positive numbers, or an unknown modality.

        >>> v = Volume.from_array(np.arange(24.0).reshape(2, 3, 4), spacing=(2, 1, 1))
        >>> v.shape, v.spacing, v.meta["modality"], float(v.data.max())
        ((2, 3, 4), (2.0, 1.0, 1.0), 'unknown', 1.0)
        """
        if _is_nibabel(array) or _is_pyvista(array):
            if spacing is not None:
                raise ValueError("a nibabel or PyVista image carries its own spacing: leave spacing out")
            convert = cls.from_nibabel if _is_nibabel(array) else cls.from_pyvista
            return convert(array, modality=modality, name=name, normalise=normalise, percentiles=percentiles,
                           intensity=intensity)  # fmt: skip
        device = array.device if isinstance(array, torch.Tensor) else None
        data = array.detach().cpu().numpy() if isinstance(array, torch.Tensor) else np.asarray(array)
        if data.ndim != 3:
            raise ValueError(f"Volume.from_array needs a 3-D array (D, H, W); got shape {data.shape}")
        vol = _wrap(data, _check_spacing(spacing), name, "array", modality, normalise, percentiles, intensity)
        return vol if device is None or device.type == "cpu" else vol.to(device)

    @classmethod
    def from_nibabel(cls, image, modality: str | None = None, name: str = "", normalise: bool = True,
                     **options) -> Volume:  # fmt: skip
        """A nibabel image (``nibabel.Nifti1Image``, ``Nifti2Image``, ... — anything with an affine) as a
        :class:`Volume`: reoriented through its affine and mapped exactly as :func:`load_volume` reads a ``.nii``
        file; ``options`` are :meth:`from_array`'s ``percentiles`` and ``intensity``."""
        data, spacing = _nibabel_world(image, "Volume.from_nibabel: ")
        return _wrap(data, spacing, name, "nibabel", modality, normalise, **_options(options))

    @classmethod
    def from_pyvista(cls, grid, modality: str | None = None, name: str = "", normalise: bool = True, *,
                     scalars: str | None = None, **options) -> Volume:  # fmt: skip
        """A ``pyvista.ImageData`` (``UniformGrid``) as a :class:`Volume`.

        VTK's world ``x, y, z`` are taken as lfnet's (array ``[z, y, x]``, spacing ``(sz, sy, sx)``); a direction
        matrix that permutes or flips the axes is honoured, a rotated one is refused. ``scalars`` names the point
        (or cell) array to read (default: the active scalars, point data first); ``options`` are
        :meth:`from_array`'s ``percentiles`` and ``intensity``.
        """
        data, spacing = _pyvista_world(grid, scalars)
        return _wrap(data, spacing, name, "pyvista", modality, normalise, **_options(options))


#: the modalities :meth:`Volume.from_array` accepts (``None``: detect); CT is read in HU, MR by percentiles
MODALITIES = ("CT", "MR")


def _check_modality(modality: str | None) -> str | None:
    if modality is None:
        return None
    m = str(modality).strip().upper()
    if m not in MODALITIES:
        raise ValueError(f"unknown modality {modality!r}; known: {', '.join(MODALITIES)} (or None to detect it)")
    return m


def _check_spacing(spacing) -> tuple[float, float, float]:
    if spacing is None:
        return (1.0, 1.0, 1.0)
    try:
        values = np.broadcast_to(np.asarray(spacing, dtype=np.float64), (3,)) if np.ndim(spacing) == 0 else None
        values = np.asarray(spacing, dtype=np.float64).reshape(-1) if values is None else values
    except (TypeError, ValueError):
        values = np.array([np.nan])
    if values.shape != (3,) or not (np.isfinite(values).all() and (values > 0).all()):
        raise ValueError(f"spacing must be three finite positive numbers (sz, sy, sx) or one; got {spacing!r}")
    return tuple(float(v) for v in values)  # type: ignore[return-value]


def _wrap(data, spacing, name, source: str, modality, normalise, percentiles, intensity) -> Volume:
    """:func:`_from_raw` for the ``Volume.from_*`` constructors: ``meta["source"]``, a given modality's reason."""
    where = f"Volume.from_{source}: "
    hint = _check_modality(modality)
    vol = _from_raw(np.asarray(data), spacing, name, {"source": source}, hint=hint, keep=None, normalise=normalise,
                    percentiles=percentiles, intensity=intensity, where=where)  # fmt: skip
    if hint is not None:
        vol.meta["modality_reason"] = f"{hint} given to Volume.from_{source}"
    return vol


def _options(options: dict) -> dict:
    unknown = set(options) - {"percentiles", "intensity"}
    if unknown:
        raise TypeError(f"unexpected keyword arguments {sorted(unknown)}; expected percentiles, intensity")
    return {"percentiles": options.get("percentiles", (0.5, 99.5)), "intensity": options.get("intensity", "auto")}


def _is_nibabel(obj) -> bool:
    return hasattr(obj, "affine") and hasattr(obj, "dataobj") and hasattr(obj, "header")


def _is_pyvista(obj) -> bool:
    return any(c.__module__.split(".")[0] == "pyvista" and c.__name__ in ("ImageData", "UniformGrid")
               for c in type(obj).__mro__)  # fmt: skip


def load_volume(
    path: str | os.PathLike,
    normalise: bool = True,
    percentiles: tuple[float, float] | None = (0.5, 99.5),
    name: str | None = None,
    *,
    series: str | None = None,
    intensity="auto",
    compact="auto",
    downsample: int = 1,
    level="auto",
    memory_budget=None,
    camera=None,
) -> Volume:
    """Read a volume file or a DICOM folder into a :class:`Volume` in the project's world orientation.

    Supported: ``.npy`` (array already ``D×H×W`` = world ``z, y, x``, unit spacing), ``.nii``/``.nii.gz``
    (NIfTI via nibabel), ``.nrrd``/``.nhdr`` (pynrrd), ``.mhd``/``.mha`` (MetaImage, with its ``.raw``),
    a **folder of DICOM slices** or a multi-frame DICOM file (:mod:`lfnet.io.dicom`; ``.dcm`` or any file with
    the DICOM preamble), and InVesalius ``.inv3`` projects (:mod:`lfnet.io.invesalius`). Medical images are
    reoriented from their affine / direction cosines (RAS+ or LPS) so that superior is world ``+y``,
    anterior is ``+z`` and the subject's left is ``+x`` — a head stands upright facing the default camera.

    Intensities (:mod:`lfnet.io.intensity`): with ``intensity="auto"`` a CT (DICOM ``Modality`` or HU-like
    values) is mapped through the fixed window [−1024, 3071] HU, anything else through ``percentiles``;
    padding (``PixelPaddingValue``) becomes 0. ``volume.meta`` records ``modality``, ``modality_reason`` and
    ``intensity`` (an :class:`~lfnet.io.intensity.IntensityMapping`); ``lfnet.io.intensity.volume_record``
    turns them into the ``timings.json`` entry.

    Args:
        path: the file, or a folder holding a DICOM series.
        normalise: map intensities to [0, 1] (otherwise the data must already be in [0, 1]).
        percentiles: the robust window of non-CT volumes, see :func:`normalise_intensity`.
        name: the volume's name (default: the file or folder name without suffix).
        series: the DICOM ``SeriesInstanceUID`` to read when a folder holds several (``volume.series=UID``).
        intensity: ``"auto"``, ``"ct"``, ``"percentile"`` or an ``IntensityMapping`` (see
            :func:`lfnet.io.intensity.choose_mapping`).
        compact: hold the voxels as 16-bit levels (:mod:`lfnet.io.store`: 2 bytes a voxel, built slab by slab from
            the file, which ``.npy`` files map rather than read) — ``"auto"``: for more than
            :data:`COMPACT_MIN_VOXELS` voxels; ``True``/``False``: always/never (``volume.compact``).
        downsample: store the mean of every ``f × f × f`` block (``volume.downsample``; compact only): ``f³`` times
            less memory, for a volume that does not fit.
        level: an OME-Zarr pyramid's level (``volume.level``): ``N`` (0 = the finest), or ``"auto"``: with a
            ``camera``, the coarsest whose voxel projects to at most one pixel of its views (:mod:`lfnet.io.lod`);
            without one, the finest whose whole fits ``memory_budget``.
        memory_budget: bytes (or ``"2GB"``) the pyramid's voxels may take, the held level and the cache of decoded
            chunks (``volume.memory_budget``; default: a quarter of the available memory, at most 2 GB).
        camera: a :class:`~lfnet.camera.LightFieldCamera`: an OME-Zarr pyramid is read at the level its views need
            and only within their frusta (a region, placed where it sits in the whole volume).

    Raises:
        FileNotFoundError: when the file or folder does not exist.
        ValueError: for an unknown suffix, an unreadable or truncated file, bad contents, or (DICOM) several
            series, missing slices, mixed slice sizes, undecodable pixel data — each in one line.

    NaN and Inf voxels do not fail: they are replaced by the lowest finite value (background after the intensity
    mapping; zeros when no voxel is finite) and counted in ``meta["nonfinite_voxels"]``
    (:func:`replace_nonfinite`; ``lfnet-synth`` warns).
    """
    path = Path(path)
    from lfnet.io.ome_zarr.read import is_ome_zarr

    if is_ome_zarr(path):
        if series is not None or int(downsample) != 1:
            raise ValueError(f"{path}: volume.series and volume.downsample do not apply to an OME-Zarr pyramid: "
                             "choose its level with volume.level")  # fmt: skip
        return _load_pyramid(path, level=level, memory_budget=memory_budget, camera=camera, name=name,
                             normalise=normalise, percentiles=percentiles, intensity=intensity,
                             compact=compact)  # fmt: skip
    if level not in ("auto", None, 0):
        raise ValueError(f"volume.level={level} applies to OME-Zarr pyramids only, not to {path}")
    raw = read_raw(path, series=series)  # (lfnet.io.readers: every format, raw voxels in world axes)
    data, spacing, keep, extra = raw.data, raw.spacing, raw.keep, raw.meta
    suffix = "" if path.is_dir() else _suffix(path)
    if name is not None:
        label = name
    elif path.is_dir():
        label = path.name
    else:
        label = path.name[: -len(suffix)] if suffix else path.stem
    hint = extra.pop("modality", None) or None
    return _from_raw(data, spacing, label, {"path": str(path), **extra}, hint=hint, keep=keep, normalise=normalise,
                     percentiles=percentiles, intensity=intensity, where=f"{path}: ", compact=compact,
                     downsample=downsample)  # fmt: skip


def _load_pyramid(path: Path, *, level, memory_budget, camera, name, normalise, percentiles, intensity,
                  compact) -> Volume:  # fmt: skip
    """An OME-Zarr pyramid's level (and, with a camera, the region of it the views see) as a :class:`Volume`
    (:func:`lfnet.io.lod.read_level` reads it)."""
    t0 = time.perf_counter()
    lv = read_level(path, level=level, memory_budget=memory_budget, camera=camera, normalise=normalise,
                    percentiles=percentiles, intensity=intensity)  # fmt: skip
    hint = lv.modality if lv.modality in MODALITIES else None
    label = name if name is not None else path.name.removesuffix(".zarr").removesuffix(".ome")
    vol = _from_raw(lv.data, lv.spacing, label, lv.meta, hint=hint, keep=None, normalise=normalise,
                    percentiles=percentiles, intensity=lv.mapping, where=f"{path}: ", compact=compact)  # fmt: skip
    vol.meta["load_ms"] = 1e3 * (time.perf_counter() - t0)
    vol.__dict__["_pyramid"] = lv.pyramid  # (the open levels and their cache of decoded chunks, for a later view)
    return vol


def _from_raw(data: np.ndarray, spacing, name: str, meta: dict, *, hint: str | None, keep: np.ndarray | None,
              normalise: bool, percentiles, intensity, where: str = "", compact=False,
              downsample: int = 1) -> Volume:  # fmt: skip
    """Raw voxels → a :class:`Volume` (:func:`lfnet.io.voxels.map_voxels`: the checks, NaN/Inf replacement, modality
    and intensity mapping shared by :func:`load_volume` and :meth:`Volume.from_array`; ``where`` prefixes the error
    messages; ``compact``: as 16-bit levels)."""
    mapped = map_voxels(data, spacing, meta, hint=hint, keep=keep, normalise=normalise, percentiles=percentiles,
                        intensity=intensity, where=where, compact=compact, downsample=downsample)  # fmt: skip
    if mapped.store is not None:
        return Volume.from_store(mapped.store, spacing=mapped.spacing, name=name, meta=mapped.meta)
    return Volume(mapped.data, spacing=mapped.spacing, name=name, meta=mapped.meta)
