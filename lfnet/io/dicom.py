"""DICOM input: a folder holding one series of slices, or one multi-frame (enhanced) file, via pydicom.

Finding the series is :mod:`lfnet.io.dicom_series`; this module turns one into voxels in lfnet's world.

What the reader does (and the decisions it takes):

- **Series**: every file under the folder (recursively) that pydicom reads as DICOM and that holds pixel
  data is grouped by ``SeriesInstanceUID``; other files (``DICOMDIR``, reports, stray files) are skipped.
  Several series → a ``ValueError`` listing each (UID, description, slice count) and saying
  ``volume.series=UID``.
- **Geometry**: frames are sorted by their ``ImagePositionPatient`` projected on the slice normal
  (``row × column`` of ``ImageOrientationPatient``); the in-plane spacing is ``PixelSpacing`` and the
  slice spacing the *measured* distance between neighbouring positions (``SliceThickness`` and
  ``SpacingBetweenSlices`` are not trusted). Directions are LPS (DICOM's patient space), turned into lfnet's
  world by :func:`lfnet.io.orientation.orient_by_directions` — the helper the NRRD and MetaImage readers use.
- **Uneven spacing** (neighbour distances differing by more than 1 % and 0.001 mm): the stack is
  **resampled** linearly along the normal onto the smallest distance, with a warning; ``meta["resampled"]``
  says so. A distance that is a whole multiple (≥ 2) of the others is taken as **missing slices** and is an
  error naming the two files around the hole. Two frames at one position are an error too.
- **Gantry tilt** (positions drifting across the slice plane): each slice is shifted in its plane
  (linear interpolation) so that the stack stands orthogonal; uncovered pixels become padding.
- **Values**: ``RescaleSlope``/``RescaleIntercept`` are applied per frame (HU for CT). Stored values equal
  to ``PixelPaddingValue`` (or in the range it spans with ``PixelPaddingRangeLimit``) are returned as a
  padding mask, which the intensity mapping turns transparent.
- **Errors**: a slice whose size, orientation or pixel spacing differs from the rest, a file without a
  position, pixel data that cannot be decoded (e.g. a compressed transfer syntax with no decoder installed):
  one line naming the file.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# the series discovery lives in dicom_series (issue #39); its names here stay importable
from lfnet.io.dicom_series import SeriesInfo, dcmread, is_dicom_file, list_series, select_series  # noqa: F401

__all__ = ["DicomVolume", "is_dicom_file", "list_series", "read_dicom"]

_TOL_DIR = 1e-4  # direction cosines that differ by more are "different orientations"
_TOL_SPACING = 1e-3  # mm


@dataclass
class DicomVolume:
    """What :func:`read_dicom` returns, before intensity mapping.

    Attributes:
        data: float32 ``D×H×W`` raw values (HU for CT) in lfnet's world orientation (z=A, y=S, x=L).
        spacing: ``(sz, sy, sx)`` in mm, one per array axis.
        keep: boolean mask of the same shape, ``False`` for padding voxels (``None`` when there is none).
        meta: ``modality``, ``series_uid``, ``series_description``, ``n_slices``, ``source`` and, when the
            stack was resampled, ``resampled``.
    """

    data: np.ndarray
    spacing: tuple[float, float, float]
    keep: np.ndarray | None
    meta: dict


@dataclass
class _Frame:
    source: str  # file name, or "file [frame k]"
    path: Path
    index: int | None  # frame number in a multi-frame file
    position: np.ndarray
    row_dir: np.ndarray  # direction of increasing column index (along a row)
    col_dir: np.ndarray  # direction of increasing row index (down a column)
    pixel_spacing: tuple[float, float]  # (between rows, between columns)
    slope: float
    intercept: float
    shape: tuple[int, int]


def _floats(value, n: int, what: str, source: str) -> np.ndarray:
    try:
        arr = np.asarray([float(v) for v in value], dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.shape != (n,) or not np.isfinite(arr).all():
        raise ValueError(f"{source}: bad {what} {value!r}")
    return arr


def _find(fg, shared, seq: str, attr: str):
    """An attribute from a per-frame functional group, else the shared one (enhanced multi-frame)."""
    for group in (fg, shared):
        if group is not None and seq in group and len(group[seq].value) and attr in group[seq].value[0]:
            return group[seq].value[0][attr].value
    return None


def _frames_of(path: Path, ds) -> list[_Frame]:
    n = int(getattr(ds, "NumberOfFrames", 1) or 1)
    shape = (int(ds.Rows), int(ds.Columns))
    if n == 1 and "PerFrameFunctionalGroupsSequence" not in ds:
        if "ImagePositionPatient" not in ds:
            raise ValueError(f"{path}: slice lacks ImagePositionPatient (cannot place it in the stack)")
        if "ImageOrientationPatient" not in ds:
            raise ValueError(f"{path}: slice lacks ImageOrientationPatient")
        iop = _floats(ds.ImageOrientationPatient, 6, "ImageOrientationPatient", str(path))
        ps = _floats(getattr(ds, "PixelSpacing", [1.0, 1.0]), 2, "PixelSpacing", str(path))
        return [
            _Frame(
                source=path.name,
                path=path,
                index=None,
                position=_floats(ds.ImagePositionPatient, 3, "ImagePositionPatient", str(path)),
                row_dir=iop[:3],
                col_dir=iop[3:],
                pixel_spacing=(float(ps[0]), float(ps[1])),
                slope=float(getattr(ds, "RescaleSlope", 1.0) or 1.0),
                intercept=float(getattr(ds, "RescaleIntercept", 0.0) or 0.0),
                shape=shape,
            )
        ]
    shared_seq = ds.get("SharedFunctionalGroupsSequence")
    shared = shared_seq[0] if shared_seq else None
    per = ds.get("PerFrameFunctionalGroupsSequence")
    frames = []
    top_iop = getattr(ds, "ImageOrientationPatient", None)
    top_ipp = getattr(ds, "ImagePositionPatient", None)
    for f in range(n):
        fg = per[f] if per is not None and f < len(per) else None
        src = f"{path.name} [frame {f}]"
        iop = _find(fg, shared, "PlaneOrientationSequence", "ImageOrientationPatient") or top_iop
        if iop is None:
            raise ValueError(f"{path}: frame {f} has no ImageOrientationPatient")
        iop = _floats(iop, 6, "ImageOrientationPatient", src)
        ps = _find(fg, shared, "PixelMeasuresSequence", "PixelSpacing") or getattr(ds, "PixelSpacing", [1.0, 1.0])
        ps = _floats(ps, 2, "PixelSpacing", src)
        ipp = _find(fg, shared, "PlanePositionSequence", "ImagePositionPatient")
        if ipp is not None:
            ipp = _floats(ipp, 3, "ImagePositionPatient", src)
        elif top_ipp is not None and "SpacingBetweenSlices" in ds:  # legacy multi-frame: evenly stacked
            normal = np.cross(iop[:3], iop[3:])
            ipp = _floats(top_ipp, 3, "ImagePositionPatient", src) + f * float(ds.SpacingBetweenSlices) * normal
        else:
            raise ValueError(f"{path}: frame {f} has no ImagePositionPatient (PlanePositionSequence)")
        slope = _find(fg, shared, "PixelValueTransformationSequence", "RescaleSlope")
        inter = _find(fg, shared, "PixelValueTransformationSequence", "RescaleIntercept")
        frames.append(
            _Frame(
                source=src,
                path=path,
                index=f,
                position=ipp,
                row_dir=iop[:3],
                col_dir=iop[3:],
                pixel_spacing=(float(ps[0]), float(ps[1])),
                slope=float(slope if slope is not None else getattr(ds, "RescaleSlope", 1.0) or 1.0),
                intercept=float(inter if inter is not None else getattr(ds, "RescaleIntercept", 0.0) or 0.0),
                shape=shape,
            )
        )
    return frames


def _padding_of(ds) -> tuple[float, float] | None:
    """The stored-value range that marks padding (``PixelPaddingValue`` [… ``PixelPaddingRangeLimit``])."""
    if "PixelPaddingValue" not in ds:
        return None
    signed = int(getattr(ds, "PixelRepresentation", 0) or 0) == 1
    bits = int(getattr(ds, "BitsStored", 16) or 16)

    def fix(v):
        v = int(v)
        if signed and v >= 2 ** (bits - 1):  # a signed value read through an unsigned VR
            v -= 2**bits
        return v

    a = fix(ds.PixelPaddingValue)
    b = fix(ds.PixelPaddingRangeLimit) if "PixelPaddingRangeLimit" in ds else a
    return float(min(a, b)), float(max(a, b))


def _decode(path: Path, source: str):
    ds = dcmread(path, header_only=False)
    if ds is None:
        raise ValueError(f"{source}: not readable as DICOM any more")
    try:
        arr = ds.pixel_array
    except Exception as exc:
        ts = getattr(getattr(ds, "file_meta", None), "TransferSyntaxUID", None)
        name = f"{ts.name} ({ts})" if ts is not None else "unknown transfer syntax"
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(
            f"{source}: cannot decode pixel data in {name}: {msg} "
            "(install a decoder, e.g. pip install pylibjpeg pylibjpeg-libjpeg pylibjpeg-openjpeg)"
        ) from exc
    if int(getattr(ds, "SamplesPerPixel", 1) or 1) != 1:
        raise ValueError(f"{source}: colour images (SamplesPerPixel={ds.SamplesPerPixel}) are not scalar volumes")
    return ds, np.asarray(arr)


def _check_consistent(frames: list[_Frame]) -> None:
    ref = frames[0]
    for fr in frames[1:]:
        if fr.shape != ref.shape:
            raise ValueError(
                f"{fr.source}: slice size {fr.shape[0]}x{fr.shape[1]} differs from {ref.source} "
                f"({ref.shape[0]}x{ref.shape[1]})"
            )
        if np.abs(fr.row_dir - ref.row_dir).max() > _TOL_DIR or np.abs(fr.col_dir - ref.col_dir).max() > _TOL_DIR:
            raise ValueError(f"{fr.source}: ImageOrientationPatient differs from {ref.source} (mixed orientations)")
        if max(abs(a - b) for a, b in zip(fr.pixel_spacing, ref.pixel_spacing)) > _TOL_SPACING:
            raise ValueError(
                f"{fr.source}: PixelSpacing {fr.pixel_spacing} differs from {ref.source} ({ref.pixel_spacing})"
            )


def read_dicom(path: str | Path, series: str | None = None) -> DicomVolume:
    """Read a DICOM series (a folder) or a multi-frame DICOM file into raw values in lfnet's orientation.

    Args:
        path: a folder with the slices of one series (or several, with ``series``), or one DICOM file holding
            a multi-frame image.
        series: the ``SeriesInstanceUID`` to read when the folder holds several.

    Returns:
        :class:`DicomVolume` (raw values; :func:`lfnet.volume.load_volume` maps them to [0, 1]).

    Raises:
        ValueError: in one line — several series without ``series``, an unknown UID, missing slices,
            duplicate positions, inconsistent sizes/orientations/spacings, undecodable pixel data, fewer than
            two slices.
    """
    from lfnet.io.orientation import orient_by_directions

    path = Path(path)
    if path.is_dir():
        uid, members = select_series(path, series)
    else:
        ds = dcmread(path, header_only=True)
        if ds is None or "Rows" not in ds:
            raise ValueError(f"{path}: not a DICOM image file")
        uid = str(getattr(ds, "SeriesInstanceUID", ""))
        if series is not None and uid != str(series):
            raise ValueError(f"{path}: holds series {uid}, not the requested {series}")
        members = [(path, ds)]
    ds0 = members[0][1]
    frames: list[_Frame] = []
    for p, ds in members:
        frames.extend(_frames_of(p, ds))
    if len(frames) < 2:
        raise ValueError(f"{path}: a single slice ({frames[0].source}) is not a volume; need a series of slices")
    _check_consistent(frames)

    ref = frames[0]
    normal = np.cross(ref.row_dir, ref.col_dir)
    norm = float(np.linalg.norm(normal))
    if norm < 1e-6:
        raise ValueError(f"{ref.source}: ImageOrientationPatient row and column directions are parallel")
    normal /= norm
    dist = np.asarray([fr.position @ normal for fr in frames])
    order = np.argsort(dist, kind="stable")
    frames = [frames[i] for i in order]
    dist = dist[order]
    gaps = np.diff(dist)
    for k, g in enumerate(gaps):
        if g < _TOL_SPACING:
            raise ValueError(
                f"{frames[k].source} and {frames[k + 1].source} lie at the same position ({dist[k]:.4g} mm along "
                "the slice normal): the series holds more than one volume"
            )
    g_med = float(np.median(gaps))
    uneven = np.abs(gaps - g_med) > max(0.01 * g_med, _TOL_SPACING)
    if uneven.any():
        ratio = gaps / g_med
        whole = np.abs(ratio - np.round(ratio)) < 0.1
        holes = uneven & whole & (np.round(ratio) >= 2)
        if holes.any() and not (uneven & ~holes).any():
            k = int(np.argmax(holes))
            n_missing = int(round(ratio[k])) - 1
            raise ValueError(
                f"{frames[k].source} and {frames[k + 1].source}: {n_missing} missing slice(s) between them "
                f"(gap {gaps[k]:.4g} mm where the series steps {g_med:.4g} mm)"
            )

    # decode pixels, frame by frame (a multi-frame file is decoded once)
    rows, cols = ref.shape
    raw = np.empty((len(frames), rows, cols), np.float32)
    keep = np.ones(raw.shape, bool)
    cache: dict[Path, tuple] = {}
    modality = str(getattr(ds0, "Modality", "") or "")
    any_padding = False
    for k, fr in enumerate(frames):
        if fr.path not in cache:
            cache = {fr.path: _decode(fr.path, fr.source if fr.index is None else fr.path.name)}
        ds, arr = cache[fr.path]
        px = arr if arr.ndim == 2 else arr[fr.index or 0]
        if px.shape != (rows, cols):
            raise ValueError(f"{fr.source}: pixel data of shape {px.shape} does not match Rows x Columns {rows}x{cols}")
        pad = _padding_of(ds)
        if pad is not None:
            mask = (px >= pad[0]) & (px <= pad[1])
            if mask.any():
                keep[k] = ~mask
                any_padding = True
        raw[k] = px.astype(np.float64) * fr.slope + fr.intercept
    cache.clear()

    meta: dict = {
        "modality": modality,
        "series_uid": uid,
        "series_description": str(getattr(ds0, "SeriesDescription", "") or ""),
        "n_slices": len(frames),
        "source": "dicom",
    }
    px_row, px_col = ref.pixel_spacing
    # gantry tilt: positions drift across the slice plane → shift each slice back in its plane
    drift = np.stack([fr.position - frames[0].position - (d - dist[0]) * normal for fr, d in zip(frames, dist)])
    shift_px = np.stack([drift @ ref.col_dir / px_row, drift @ ref.row_dir / px_col], axis=1)  # (rows, cols)
    if np.abs(shift_px).max() > 0.5:
        raw, keep = _untilt(raw, keep, shift_px)
        any_padding = any_padding or not keep.all()
        tilt = float(np.degrees(np.arctan2(np.linalg.norm(drift[-1]), dist[-1] - dist[0])))
        meta["resampled"] = {"reason": f"gantry tilt {tilt:.2f} deg: slices shifted in their plane"}
        warnings.warn(f"{path}: gantry tilt of {tilt:.2f} deg; slices shifted to an orthogonal stack", stacklevel=2)
    if uneven.any():
        raw, keep, step = _resample_even(raw, keep, dist)
        meta["resampled"] = {
            "reason": "uneven slice spacing",
            "gaps_mm": [float(gaps.min()), float(gaps.max())],
            "spacing_mm": step,
        }
        warnings.warn(
            f"{path}: uneven slice spacing ({gaps.min():.4g}-{gaps.max():.4g} mm); resampled linearly to {step:.4g} mm",
            stacklevel=2,
        )
    else:
        step = float((dist[-1] - dist[0]) / (len(dist) - 1))

    directions = np.stack([normal, ref.col_dir, ref.row_dir])  # array axes (k, j, i) in LPS
    spacing_ijk = np.asarray([step, px_row, px_col])
    world, spacing = orient_by_directions(raw, directions, spacing_ijk, lps=True)
    keep_world = None
    if any_padding:
        keep_world, _ = orient_by_directions(keep, directions, spacing_ijk, lps=True)
        meta["padding_voxels"] = int((~keep_world).sum())
    return DicomVolume(np.ascontiguousarray(world, np.float32), tuple(float(s) for s in spacing), keep_world, meta)


def _untilt(raw: np.ndarray, keep: np.ndarray, shift_px: np.ndarray):
    """Resample slice ``k`` onto slice 0's in-plane grid; pixels from outside the slice → padding.

    Slice ``k``'s pixel ``p`` lies over slice 0's pixel ``p + shift_px[k]``, so the output at ``q`` reads the
    slice at ``q − shift_px[k]`` — which is what ``ndimage.shift(slice, shift_px[k])`` computes.
    """
    from scipy import ndimage

    out = np.empty_like(raw)
    out_keep = np.empty_like(keep)
    fill = float(raw.min())  # uncovered pixels: the lowest value (air or padding), masked as padding anyway
    for k in range(raw.shape[0]):
        out[k] = ndimage.shift(raw[k], shift_px[k], order=1, mode="constant", cval=fill)
        moved = ndimage.shift(keep[k].astype(np.float32), shift_px[k], order=1, mode="constant", cval=0.0)
        out_keep[k] = moved > 0.999
    return out, out_keep


def _resample_even(raw: np.ndarray, keep: np.ndarray, dist: np.ndarray):
    """Linear resampling of an unevenly spaced stack onto its smallest gap."""
    step = float(np.diff(dist).min())
    n = int(np.floor((dist[-1] - dist[0]) / step + 1e-6)) + 1
    targets = dist[0] + step * np.arange(n)
    k1 = np.clip(np.searchsorted(dist, targets, side="right"), 1, len(dist) - 1)
    k0 = k1 - 1
    w = ((targets - dist[k0]) / (dist[k1] - dist[k0])).astype(np.float32)[:, None, None]
    out = (1.0 - w) * raw[k0] + w * raw[k1]
    w0 = w[:, 0, 0]
    out_keep = (keep[k0] | (w0 >= 1.0)[:, None, None]) & (keep[k1] | (w0 <= 0.0)[:, None, None])
    return out.astype(np.float32), out_keep, step
