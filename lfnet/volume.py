"""Scalar volumes: the :class:`Volume` container, file loaders and intensity normalisation.

Convention (see ``docs/conventions.md``):
    A volume's array has axes ``(D, H, W)`` which map to world ``(z, y, x)``. Its box spans the first to the
    last voxel centre (as VTK and ``grid_sample(align_corners=True)`` do), is centred at the origin and scaled
    so that its longest physical side is 1. World ``+y`` is *up* (a head's vertex), ``+z`` points towards a
    viewer looking at the face (anterior), ``+x`` is the subject's left (so the default camera, which sits on
    ``+z`` looking down ``-z``, sees the face the right way round).
"""

from __future__ import annotations

import gzip
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from lfnet.io.orientation import orient_by_directions, ras_to_world
from lfnet.io.store import VolumeStore, build_store

__all__ = ["COMPACT_MIN_VOXELS", "MODALITIES", "SUPPORTED_SUFFIXES", "Volume", "load_volume", "normalise_intensity",
           "replace_nonfinite"]  # fmt: skip

#: ``compact="auto"`` holds a file with more voxels than this (161³) as 16-bit levels (:mod:`lfnet.io.store`): at 256³
#: the float32 Sobel gradient already delays the first lit picture by 3–6 s (docs/benchmarks.md, issue #31)
COMPACT_MIN_VOXELS = 1 << 22

SUPPORTED_SUFFIXES = (".npy", ".nii", ".nii.gz", ".nrrd", ".nhdr", ".mhd", ".mha", ".inv3", ".dcm")
DICOM_SUFFIXES = (".dcm", ".dicom", ".ima")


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
        """World units per physical unit: the longest side becomes 1."""
        return 1.0 / max(self.physical_size)

    @property
    def extent(self) -> tuple[float, float, float]:
        """World-space side lengths ``(z, y, x)`` of the volume box (the longest is 1)."""
        s = self.world_scale
        return tuple(round(p * s, 12) for p in self.physical_size)  # type: ignore[return-value]

    @property
    def unit_distance(self) -> float:
        """The transfer function's opacity unit in world units: one voxel spacing along the longest axis."""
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


def normalise_intensity(data: np.ndarray, percentiles: tuple[float, float] | None = (0.5, 99.5)) -> np.ndarray:
    """Map raw intensities to [0, 1] by robust percentiles (values outside are clipped).

    Args:
        data: any real array.
        percentiles: lower and upper percentile mapped to 0 and 1; ``None`` uses the minimum and maximum.

    Returns:
        float32 array of the same shape in [0, 1]; a constant array maps to zeros.

    Raises:
        ValueError: for NaN/inf values or percentiles outside [0, 100] / not ascending.
    """
    arr = np.asarray(data, dtype=np.float64)
    if arr.size == 0:
        raise ValueError("cannot normalise an empty array")
    if not np.isfinite(arr).all():
        raise ValueError(f"volume contains {int((~np.isfinite(arr)).sum())} NaN or infinite voxels")
    if percentiles is None:
        lo, hi = float(arr.min()), float(arr.max())
    else:
        p_lo, p_hi = percentiles
        if not (0.0 <= p_lo < p_hi <= 100.0):
            raise ValueError(f"percentiles must satisfy 0 <= low < high <= 100; got {percentiles}")
        lo, hi = (float(v) for v in np.percentile(arr, [p_lo, p_hi]))
    if hi <= lo:
        return np.zeros(arr.shape, np.float32)
    return np.clip((arr - lo) / (hi - lo), 0.0, 1.0).astype(np.float32)


def replace_nonfinite(data: np.ndarray) -> tuple[np.ndarray, int]:
    """NaN and ±Inf voxels replaced by the lowest finite value (so intensity mapping makes them background, 0), and
    their count. A volume with no finite voxel becomes zeros (:mod:`lfnet.stability.scene_checks` warns).

    >>> replace_nonfinite(np.array([0.5, np.nan, 2.0, np.inf]))
    (array([0.5, 0.5, 2. , 0.5]), 2)
    """
    if not np.issubdtype(data.dtype, np.floating):
        return data, 0
    bad = ~np.isfinite(data)
    n = int(bad.sum())
    if n == 0:
        return data, 0
    fill = float(data[~bad].min()) if n < data.size else 0.0
    return np.where(bad, fill, data).astype(data.dtype, copy=False), n


def _suffix(path: Path) -> str:
    name = path.name.lower()
    for suf in sorted(SUPPORTED_SUFFIXES, key=len, reverse=True):
        if name.endswith(suf):
            return suf
    return path.suffix.lower()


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

    Raises:
        FileNotFoundError: when the file or folder does not exist.
        ValueError: for an unknown suffix, an unreadable or truncated file, bad contents, or (DICOM) several
            series, missing slices, mixed slice sizes, undecodable pixel data — each in one line.

    NaN and Inf voxels do not fail: they are replaced by the lowest finite value (background after the intensity
    mapping; zeros when no voxel is finite) and counted in ``meta["nonfinite_voxels"]``
    (:func:`replace_nonfinite`; ``lfnet-synth`` warns).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"volume file not found: {path}")
    suffix = "" if path.is_dir() else _suffix(path)
    readers = {
        ".npy": _read_npy,
        ".nii": _read_nifti,
        ".nii.gz": _read_nifti,
        ".nrrd": _read_nrrd,
        ".nhdr": _read_nrrd,
        ".mhd": _read_metaimage,
        ".mha": _read_metaimage,
    }
    keep = None
    extra: dict = {}
    try:
        if path.is_dir() or suffix in DICOM_SUFFIXES or (suffix not in readers and _is_dicom(path)):
            from lfnet.io.dicom import read_dicom

            dv = read_dicom(path, series=series)
            data, spacing, keep, extra = dv.data, dv.spacing, dv.keep, dv.meta
        elif series is not None:
            raise ValueError(f"volume.series={series} applies to DICOM folders only, not to {path}")
        elif suffix == ".inv3":
            from lfnet.io.invesalius import read_inv3

            data, spacing, extra = read_inv3(path)
        elif suffix in readers:
            data, spacing = readers[suffix](path)
        else:
            known = ", ".join((*SUPPORTED_SUFFIXES, "a DICOM folder"))
            raise ValueError(f"unsupported volume format {suffix!r} for {path}; supported: {known}")
    except ValueError:
        raise
    except Exception as exc:  # a library's own error from deep inside: name the file and the problem
        raise ValueError(f"cannot read volume {path}: {type(exc).__name__}: {exc}") from exc
    data = np.asarray(data)
    if data.ndim == 4 and data.shape[-1] == 1:
        data = data[..., 0]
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


def _use_compact(compact, data: np.ndarray, normalise: bool, downsample: int) -> bool:
    if compact not in ("auto", True, False):
        raise ValueError(f"volume.compact must be auto, true or false; got {compact!r}")
    if int(downsample) != 1:
        if compact is False or not normalise:
            raise ValueError("volume.downsample needs a compact, normalised volume (volume.compact=auto or true)")
        return True
    return normalise and (compact is True or (compact == "auto" and data.size > COMPACT_MIN_VOXELS))


def _from_raw(data: np.ndarray, spacing, name: str, meta: dict, *, hint: str | None, keep: np.ndarray | None,
              normalise: bool, percentiles, intensity, where: str = "", compact=False,
              downsample: int = 1) -> Volume:  # fmt: skip
    """Raw voxels → a :class:`Volume`: the checks, NaN/Inf replacement, modality and intensity mapping shared by
    :func:`load_volume` and :meth:`Volume.from_array` (``where`` prefixes the error messages); ``compact``: as
    16-bit levels built slab by slab (:func:`lfnet.io.store.build_store`)."""
    from lfnet.io.intensity import IntensityMapping, choose_mapping, detect_modality

    if data.ndim != 3:
        raise ValueError(f"{where}expected a 3-D scalar volume, got an array of shape {data.shape}")
    if not np.issubdtype(data.dtype, np.number) or np.iscomplexobj(data):
        raise ValueError(f"{where}voxel type {data.dtype} is not a real number type")
    meta = dict(meta)
    data, nonfinite = replace_nonfinite(data)  # NaN/Inf voxels: counted, rendered as background, never propagated
    if nonfinite:
        meta["nonfinite_voxels"] = nonfinite
    if _use_compact(compact, data, normalise, downsample):
        from lfnet.io.memory import check_store_fits

        t0 = time.perf_counter()
        check_store_fits(data.shape, int(downsample), where)  # refused in one line before the work, naming the knob
        modality, reason = detect_modality(data, hint=hint, keep=keep)
        mapping = choose_mapping(data, modality, percentiles, keep=keep, intensity=intensity)
        store = build_store(data, mapping.low, mapping.high, None if keep is None else ~keep, int(downsample))
        f = int(downsample)
        meta |= {"modality": modality, "modality_reason": reason, "intensity": mapping}
        meta["load_ms"] = 1e3 * (time.perf_counter() - t0)
        if f > 1:
            meta["downsample"] = f
        return Volume.from_store(store, spacing=tuple(f * float(sp) for sp in spacing), name=name, meta=meta)
    if normalise:
        modality, reason = detect_modality(data, hint=hint, keep=keep)
        mapping = choose_mapping(data, modality, percentiles, keep=keep, intensity=intensity)
        data = mapping(data, padding=None if keep is None else ~keep)
    else:
        modality, reason = (hint.upper(), "from the file") if hint else ("unknown", "normalise=False")
        mapping = IntensityMapping.identity()
    meta |= {"modality": modality, "modality_reason": reason, "intensity": mapping}
    return Volume(np.ascontiguousarray(data, dtype=np.float32), spacing=spacing, name=name, meta=meta)


def _is_dicom(path: Path) -> bool:
    from lfnet.io.dicom import is_dicom_file

    return path.is_file() and is_dicom_file(path)


def _read_npy(path: Path):
    try:  # mapped, not read: only the compact store's slab-by-slab pass touches the pages (and releases them)
        data = np.load(path, allow_pickle=False, mmap_mode="r")
    except Exception as exc:
        raise ValueError(f"cannot read {path} as .npy (truncated or not an array file): {exc}") from exc
    return data, (1.0, 1.0, 1.0)


def _read_nifti(path: Path):
    import nibabel as nib

    return _nibabel_world(nib.load(str(path)), f"{path}: ")


def _nibabel_world(img, where: str = ""):
    """A nibabel image's voxels in world axes and their spacing (reoriented through its affine)."""
    import nibabel as nib

    img = nib.as_closest_canonical(img)  # axes now point R, A, S
    data = np.asarray(img.dataobj)
    if data.ndim == 4 and data.shape[-1] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise ValueError(f"{where}expected a 3-D NIfTI image, got shape {data.shape}")
    zooms = tuple(float(z) for z in img.header.get_zooms()[:3])
    return ras_to_world(data, zooms)


def _pyvista_world(grid, scalars: str | None = None):
    """A ``pyvista.ImageData``'s scalars as a ``(z, y, x)`` array (VTK's x, y, z are lfnet's world x, y, z) and the
    spacing ``(sz, sy, sx)``; point data, or cell data when the image has no point scalars."""
    dims = tuple(int(n) for n in grid.dimensions)  # points along i, j, k
    arrays, shape = grid.point_data, dims
    values = arrays[scalars] if scalars is not None and scalars in arrays else arrays.active_scalars
    if values is None or (scalars is not None and scalars not in arrays):
        arrays, shape = grid.cell_data, tuple(max(1, n - 1) for n in dims)
        values = arrays[scalars] if scalars is not None else arrays.active_scalars
    if values is None:
        raise ValueError("the ImageData has no scalars (point_data or cell_data) to read as a volume")
    values = np.asarray(values)
    if values.ndim != 1 or values.size != int(np.prod(shape)):
        raise ValueError(f"the ImageData's scalars must be one value per point or cell of {shape}; "
                         f"got an array of shape {values.shape}")  # fmt: skip
    ijk = values.reshape(shape, order="F")  # VTK stores x fastest
    spacing_ijk = np.asarray(grid.spacing, dtype=np.float64)
    axis_dirs = np.asarray(getattr(grid, "direction_matrix", np.eye(3)), dtype=np.float64).T  # row a: axis a's way
    order = [int(np.argmax(np.abs(axis_dirs[:, w]))) for w in range(3)]  # the array axis along world x, y, z
    if sorted(order) != [0, 1, 2] or not np.allclose(np.abs(axis_dirs[order, [0, 1, 2]]), 1.0, atol=1e-6):
        raise ValueError("a rotated ImageData (direction matrix not a signed permutation) is not supported: resample "
                         "it onto the world axes first")  # fmt: skip
    xyz = np.transpose(ijk, order)
    for w, a in enumerate(order):
        if axis_dirs[a, w] < 0:
            xyz = np.flip(xyz, axis=w)
    return np.ascontiguousarray(np.transpose(xyz, (2, 1, 0))), tuple(float(spacing_ijk[a]) for a in order[::-1])


def _nrrd_mapped(path: Path):
    """The data of an uncompressed NRRD (attached or detached, ``encoding: raw``) as a read-only memory map indexed
    ``(i, j, k)`` like ``nrrd.read``'s, and its header; ``None`` for anything else (read by pynrrd instead)."""
    import nrrd
    from nrrd.reader import _determine_datatype

    with open(path, "rb") as fh:
        header = nrrd.read_header(fh)
        offset = fh.tell()
    if header.get("encoding") != "raw" or int(header.get("line skip", 0) or 0) != 0:
        return None
    data_file = header.get("data file", header.get("datafile"))
    if data_file is not None:
        if str(data_file).startswith("LIST") or "%" in str(data_file):
            return None
        target = Path(data_file) if Path(data_file).is_absolute() else path.parent / data_file
        offset = int(header.get("byte skip", 0) or 0)
    else:
        target = path
        if int(header.get("byte skip", 0) or 0) != 0:
            return None
    sizes = [int(n) for n in header["sizes"]]
    dtype = _determine_datatype(header)
    if offset < 0 or target.stat().st_size - offset < int(np.prod(sizes)) * dtype.itemsize:
        return None  # (pynrrd's own reading gives its error)
    data = np.memmap(target, dtype=dtype, mode="r", offset=offset, shape=tuple(sizes[::-1]))  # (k, j, i)
    data = data.transpose()  # (i, j, k), as nrrd.read returns it
    return (data if dtype.isnative else data.astype(dtype.newbyteorder("="))), header


def _read_nrrd(path: Path):
    import nrrd

    mapped = _nrrd_mapped(path)  # an uncompressed file is mapped, not read (lfnet.io.store reads it once, slab by slab)
    data, header = mapped if mapped is not None else nrrd.read(str(path))  # array indexed (i, j, k) in file order
    if data.ndim != 3:
        raise ValueError(f"{path}: expected a 3-D NRRD volume, got shape {data.shape}")
    dirs = header.get("space directions")
    if dirs is not None:
        dirs = np.asarray([d for d in dirs if d is not None], dtype=np.float64)
    if dirs is not None and dirs.shape == (3, 3) and np.isfinite(dirs).all():
        spacing = np.linalg.norm(dirs, axis=1)
        unit = dirs / np.where(spacing > 0, spacing, 1.0)[:, None]
        space = str(header.get("space", "left-posterior-superior")).lower()
        lps = space.startswith("left-posterior") or space == "lps"
        return orient_by_directions(data, unit, spacing, lps)
    spacings = header.get("spacings")
    spacing = np.asarray(spacings if spacings is not None else [1.0, 1.0, 1.0], dtype=np.float64)
    return orient_by_directions(data, np.eye(3), spacing, lps=False)


_MET_TYPES = {
    "MET_UCHAR": np.uint8,
    "MET_CHAR": np.int8,
    "MET_USHORT": np.uint16,
    "MET_SHORT": np.int16,
    "MET_UINT": np.uint32,
    "MET_INT": np.int32,
    "MET_ULONG": np.uint64,
    "MET_LONG": np.int64,
    "MET_ULONG_LONG": np.uint64,
    "MET_LONG_LONG": np.int64,
    "MET_FLOAT": np.float32,
    "MET_DOUBLE": np.float64,
}


def _read_metaimage(path: Path):
    """A small MetaImage reader (``.mhd`` header + raw file, or ``.mha`` with the data inline).

    Kept instead of SimpleITK: its wheel is 53 MB (274 MB installed) for one format this reader covers in
    sixty tested lines; nibabel/pynrrd already read NIfTI/NRRD and pydicom DICOM, with the control over
    padding, series and one-line errors that lfnet needs.
    """
    header: dict[str, str] = {}
    with open(path, "rb") as fh:  # the header only: uncompressed data is mapped below, not read
        for line in iter(fh.readline, b""):
            text = line.decode("latin-1").strip()
            if not text:
                continue
            m = re.match(r"^(\w+)\s*=\s*(.*)$", text)
            if not m:
                raise ValueError(f"{path}: malformed MetaImage header line {text[:60]!r}")
            header[m.group(1)] = m.group(2).strip()
            if m.group(1) == "ElementDataFile":
                break
        offset = fh.tell()
    for key in ("DimSize", "ElementType", "ElementDataFile"):
        if key not in header:
            raise ValueError(f"{path}: MetaImage header lacks {key}")
    dims = [int(v) for v in header["DimSize"].split()]
    if len(dims) != 3:
        raise ValueError(f"{path}: expected a 3-D MetaImage, DimSize = {dims}")
    etype = header["ElementType"]
    if etype not in _MET_TYPES:
        raise ValueError(f"{path}: unsupported ElementType {etype}")
    dtype = np.dtype(_MET_TYPES[etype])
    big = header.get("BinaryDataByteOrderMSB", header.get("ElementByteOrderMSB", "False")).lower() == "true"
    dtype = dtype.newbyteorder(">" if big else "<")
    n_channels = int(header.get("ElementNumberOfChannels", "1"))
    if n_channels != 1:
        raise ValueError(f"{path}: only scalar MetaImages are supported (ElementNumberOfChannels={n_channels})")
    data_file = header["ElementDataFile"]
    raw_path, start = (path, offset) if data_file == "LOCAL" else (path.parent / data_file, 0)
    if not raw_path.is_file():
        raise ValueError(f"{path}: data file {raw_path} not found")
    n_expected = int(np.prod(dims)) * dtype.itemsize
    if header.get("CompressedData", "False").lower() == "true":
        import zlib

        payload = raw_path.read_bytes()[start:]
        try:
            payload = zlib.decompress(payload)
        except zlib.error:
            payload = gzip.decompress(payload)
        size = len(payload)
    else:  # mapped: only the compact store's slab pass reads it (lfnet.io.store)
        size = raw_path.stat().st_size - start
        payload = None
    if size < n_expected:
        raise ValueError(f"{path}: truncated data: {size} bytes, expected {n_expected} for {dims} × {etype}")
    if payload is None:
        data = np.memmap(raw_path, dtype=dtype, mode="r", offset=start, shape=tuple(dims[::-1]))  # (k, j, i)
    else:
        data = np.frombuffer(payload[:n_expected], dtype=dtype).reshape(dims[::-1])
    data = np.transpose(data, (2, 1, 0))  # (i, j, k)
    if not dtype.isnative:
        data = data.astype(dtype.newbyteorder("="))
    spacing = np.asarray([float(v) for v in header.get("ElementSpacing", header.get("ElementSize", "1 1 1")).split()])
    tm = header.get("TransformMatrix", header.get("Orientation", header.get("Rotation")))
    directions = np.asarray([float(v) for v in tm.split()]).reshape(3, 3) if tm else np.eye(3)
    # MetaImage stores direction cosines column-wise: column c is the world direction of array axis c
    return orient_by_directions(data, directions.T, spacing, lps=True)
