"""The volume files lfnet reads, each into raw voxels in lfnet's world axes and their spacing (issue #37 moved them
here from :mod:`lfnet.volume`, which keeps the :class:`~lfnet.volume.Volume` type, the intensity mapping and
:func:`~lfnet.volume.load_volume`).

:func:`read_raw` dispatches on the suffix: ``.npy`` (mapped), NIfTI (nibabel), NRRD (pynrrd; uncompressed data
mapped), MetaImage (``.mhd``/``.mha``), InVesalius ``.inv3`` (:mod:`lfnet.io.invesalius`), DICOM files and folders
(:mod:`lfnet.io.dicom`); OME-Zarr folders are read by :mod:`lfnet.io.ome_zarr` (levels, regions). Every reader
returns its array indexed ``[z, y, x]`` in world axes (:mod:`lfnet.io.orientation`), a view where it can be (a memory
map stays a memory map).
"""

from __future__ import annotations

import gzip
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lfnet.io.orientation import orient_by_directions, ras_to_world

__all__ = ["DICOM_SUFFIXES", "SUPPORTED_SUFFIXES", "RawVolume", "is_dicom", "nibabel_world", "nrrd_mapped",
           "pyvista_world", "read_metaimage", "read_nifti", "read_npy", "read_nrrd", "read_raw", "suffix"]  # fmt: skip

SUPPORTED_SUFFIXES = (".npy", ".nii", ".nii.gz", ".nrrd", ".nhdr", ".mhd", ".mha", ".inv3", ".dcm")
DICOM_SUFFIXES = (".dcm", ".dicom", ".ima")


@dataclass
class RawVolume:
    """A file's voxels before the intensity mapping.

    Attributes:
        data: ``[D, H, W]`` raw values (any real dtype; possibly a read-only memory map) in world axes ``(z, y, x)``.
        spacing: ``(sz, sy, sx)``.
        keep: boolean ``[D, H, W]``, ``False`` for padding voxels (DICOM ``PixelPaddingValue``), or ``None``.
        meta: the reader's provenance (DICOM series, ``modality`` when the file says it, ...).
    """

    data: np.ndarray
    spacing: tuple[float, float, float]
    keep: np.ndarray | None = None
    meta: dict = field(default_factory=dict)


def suffix(path: Path) -> str:
    name = path.name.lower()
    for suf in sorted(SUPPORTED_SUFFIXES, key=len, reverse=True):
        if name.endswith(suf):
            return suf
    return path.suffix.lower()


def read_raw(path: str | Path, series: str | None = None) -> RawVolume:
    """The raw voxels of a volume file or a DICOM folder (see the module docstring).

    Raises:
        FileNotFoundError: when the file or folder does not exist.
        ValueError: in one line, for an unknown suffix, ``series`` given for anything but DICOM, or a file its reader
            cannot read (a library's own error is named with the file).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"volume file not found: {path}")
    suf = "" if path.is_dir() else suffix(path)
    readers = {
        ".npy": read_npy,
        ".nii": read_nifti,
        ".nii.gz": read_nifti,
        ".nrrd": read_nrrd,
        ".nhdr": read_nrrd,
        ".mhd": read_metaimage,
        ".mha": read_metaimage,
    }
    keep = None
    extra: dict = {}
    try:
        if path.is_dir() or suf in DICOM_SUFFIXES or (suf not in readers and is_dicom(path)):
            from lfnet.io.dicom import read_dicom

            dv = read_dicom(path, series=series)
            data, spacing, keep, extra = dv.data, dv.spacing, dv.keep, dv.meta
        elif series is not None:
            raise ValueError(f"volume.series={series} applies to DICOM folders only, not to {path}")
        elif suf == ".inv3":
            from lfnet.io.invesalius import read_inv3

            data, spacing, extra = read_inv3(path)
        elif suf in readers:
            data, spacing = readers[suf](path)
        else:
            known = ", ".join((*SUPPORTED_SUFFIXES, "an OME-Zarr folder", "a DICOM folder"))
            raise ValueError(f"unsupported volume format {suf!r} for {path}; supported: {known}")
    except ValueError:
        raise
    except Exception as exc:  # a library's own error from deep inside: name the file and the problem
        raise ValueError(f"cannot read volume {path}: {type(exc).__name__}: {exc}") from exc
    data = np.asarray(data)
    if data.ndim == 4 and data.shape[-1] == 1:
        data = data[..., 0]
    return RawVolume(data, spacing, keep, dict(extra))


def is_dicom(path: Path) -> bool:
    from lfnet.io.dicom_series import is_dicom_file

    return path.is_file() and is_dicom_file(path)


def read_npy(path: Path):
    try:  # mapped, not read: only the compact store's slab-by-slab pass touches the pages (and releases them)
        data = np.load(path, allow_pickle=False, mmap_mode="r")
    except Exception as exc:
        raise ValueError(f"cannot read {path} as .npy (truncated or not an array file): {exc}") from exc
    return data, (1.0, 1.0, 1.0)


def read_nifti(path: Path):
    import nibabel as nib

    return nibabel_world(nib.load(str(path)), f"{path}: ")


def nibabel_world(img, where: str = ""):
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


def pyvista_world(grid, scalars: str | None = None):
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


def nrrd_mapped(path: Path):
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


def read_nrrd(path: Path):
    import nrrd

    mapped = nrrd_mapped(path)  # an uncompressed file is mapped, not read (lfnet.io.store reads it once, slab by slab)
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


def read_metaimage(path: Path):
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
