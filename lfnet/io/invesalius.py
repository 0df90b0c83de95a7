"""InVesalius 3 projects (``.inv3``): a gzipped tar holding ``main.plist`` and the raw voxel matrix.

Debian's ``invesalius-examples`` ships one (``/usr/share/doc/invesalius-examples/examples/Cranium.inv3``, a
head CT in HU). The project's ``main.plist`` gives the matrix file, its dtype and shape (slices, rows,
columns), the spacing (x, y, z in mm), the modality and the slice orientation; it stores no direction
cosines. InVesalius keeps axial slices bottom-up (slice index → superior) with the rows flipped for VTK
(row index → anterior); the column index is taken as the patient's left, as in DICOM's axial storage.
Only axial projects (``orientation`` 1) are read.
"""

from __future__ import annotations

import plistlib
import tarfile
from pathlib import Path

import numpy as np

__all__ = ["read_inv3"]

_AXIAL = 1


def read_inv3(path: str | Path):
    """Read an ``.inv3`` project: ``(raw world array, spacing (sz, sy, sx), meta)``.

    Raises:
        ValueError: for a file that is not an InVesalius project, a truncated matrix or a non-axial project.
    """
    from lfnet.io.orientation import orient_by_directions

    path = Path(path)
    try:
        tar = tarfile.open(path, "r:*")
    except (tarfile.TarError, OSError) as exc:
        raise ValueError(f"{path}: not an InVesalius project (not a tar archive): {exc}") from exc
    with tar:
        members = {Path(m.name).name: m for m in tar.getmembers() if m.isfile()}
        if "main.plist" not in members:
            raise ValueError(f"{path}: not an InVesalius project (no main.plist inside)")
        main = plistlib.loads(tar.extractfile(members["main.plist"]).read())
        matrix = main.get("matrix") or {}
        name = matrix.get("filename")
        if name not in members:
            raise ValueError(f"{path}: the matrix file {name!r} named in main.plist is missing")
        dtype = np.dtype(str(matrix.get("dtype", "int16"))).newbyteorder("<")
        shape = tuple(int(s) for s in matrix.get("shape", ()))
        if len(shape) != 3:
            raise ValueError(f"{path}: matrix shape {shape} is not 3-D")
        payload = tar.extractfile(members[name]).read()
    n = int(np.prod(shape)) * dtype.itemsize
    if len(payload) < n:
        raise ValueError(f"{path}: truncated matrix: {len(payload)} bytes, expected {n} for {shape} x {dtype}")
    orientation = int(main.get("orientation", _AXIAL))
    if orientation != _AXIAL:
        raise ValueError(f"{path}: only axial InVesalius projects are read (orientation={orientation})")
    # kept in the file's type (int16 HU): an integer CT maps exactly onto the compact store's levels (lfnet.io.store)
    data = np.frombuffer(payload[:n], dtype=dtype).reshape(shape)  # (k, j, i)
    if not data.dtype.isnative:
        data = data.astype(data.dtype.newbyteorder("="))
    sx, sy, sz = (float(s) for s in main.get("spacing", (1.0, 1.0, 1.0)))
    # LPS directions of the array axes: k → superior, j → anterior (rows flipped), i → left
    directions = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
    world, spacing = orient_by_directions(data, directions, np.array([sz, sy, sx]), lps=True)
    meta = {"modality": str(main.get("modality", "") or ""), "source": "invesalius", "project": main.get("name", "")}
    return np.ascontiguousarray(world), spacing, meta
