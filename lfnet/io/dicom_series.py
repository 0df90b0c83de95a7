"""Which files under a folder form which DICOM series: every file pydicom reads as DICOM and that holds an image
(header-only reads), grouped by ``SeriesInstanceUID``; ``DICOMDIR``, reports and stray files are skipped. Several
series → a ``ValueError`` listing each (UID, description, slice count) and saying ``volume.series=UID``.
:mod:`lfnet.io.dicom` reads the series chosen.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["SeriesInfo", "dcmread", "is_dicom_file", "list_series", "select_series"]


def is_dicom_file(path: str | Path) -> bool:
    """True when the file carries the DICOM preamble (``DICM`` at byte 128)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(132)
    except OSError:
        return False
    return len(head) == 132 and head[128:132] == b"DICM"


def dcmread(path: Path, header_only: bool):
    """The file read by pydicom (only its header with ``header_only``), ``None`` when it is not DICOM; a corrupt
    header is a ``ValueError`` naming the file."""
    import pydicom
    from pydicom.errors import InvalidDicomError

    try:
        return pydicom.dcmread(str(path), stop_before_pixels=header_only)
    except (InvalidDicomError, OSError, EOFError):
        return None
    except Exception as exc:  # a corrupt header: name the file
        raise ValueError(f"{path}: unreadable DICOM header: {type(exc).__name__}: {exc}") from exc


def _headers(folder: Path) -> list[tuple[Path, object]]:
    out = []
    for p in sorted(folder.rglob("*")):
        if not p.is_file() or p.name.upper() == "DICOMDIR":
            continue
        ds = dcmread(p, header_only=True)
        if ds is None:
            continue
        # stop_before_pixels drops PixelData: keep files whose rows/columns say they hold an image
        if "Rows" not in ds or "Columns" not in ds or "SeriesInstanceUID" not in ds:
            continue
        out.append((p, ds))
    return out


@dataclass(frozen=True)
class SeriesInfo:
    uid: str
    description: str
    modality: str
    n_files: int
    n_frames: int

    def describe(self) -> str:
        desc = f" {self.description!r}" if self.description else ""
        what = f"{self.n_frames} slices" if self.n_files > 1 or self.n_frames == 1 else f"{self.n_frames} frames"
        return f"{self.uid}{desc} ({self.modality or '?'}, {what})"


def _group(headers) -> dict[str, list[tuple[Path, object]]]:
    groups: dict[str, list] = {}
    for p, ds in headers:
        groups.setdefault(str(ds.SeriesInstanceUID), []).append((p, ds))
    return groups


def _info(uid: str, members) -> SeriesInfo:
    ds0 = members[0][1]
    frames = sum(int(getattr(ds, "NumberOfFrames", 1) or 1) for _, ds in members)
    return SeriesInfo(
        uid, str(getattr(ds0, "SeriesDescription", "") or ""), str(getattr(ds0, "Modality", "")), len(members), frames
    )


def list_series(folder: str | Path) -> list[SeriesInfo]:
    """The image series found under ``folder`` (header-only read)."""
    folder = Path(folder)
    return [_info(uid, m) for uid, m in _group(_headers(folder)).items()]


def select_series(folder: Path, series: str | None):
    """The one series to read under ``folder``: ``(uid, [(path, header), ...])`` — the series ``series`` names, or
    the only one; several without a choice, or an unknown UID, is a ``ValueError`` listing them."""
    headers = _headers(folder)
    if not headers:
        raise ValueError(f"{folder}: no DICOM image files found")
    groups = _group(headers)
    if series is not None:
        if str(series) not in groups:
            known = "; ".join(_info(u, m).describe() for u, m in groups.items())
            raise ValueError(f"{folder}: no series with UID {series}; found: {known}")
        return str(series), groups[str(series)]
    if len(groups) > 1:
        listing = "; ".join(_info(u, m).describe() for u, m in groups.items())
        raise ValueError(f"{folder} holds {len(groups)} series; pick one with volume.series=UID: {listing}")
    uid = next(iter(groups))
    return uid, groups[uid]
