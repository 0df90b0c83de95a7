"""Readers for real studies and the files users bring along.

- :mod:`lfnet.io.readers` — the volume files (NumPy, NIfTI, NRRD, MetaImage; DICOM and ``.inv3`` through the modules
  below) as raw voxels in world axes (:func:`~lfnet.io.readers.read_raw`);
- :mod:`lfnet.io.intensity` — modality detection (CT vs MR) and the raw → [0, 1] intensity mapping;
- :mod:`lfnet.io.voxels` — raw voxels → what a volume holds (NaN/Inf replaced, mapped, float32 or 16-bit levels);
- :mod:`lfnet.io.dicom` — DICOM series (a folder of slices) and multi-frame files; :mod:`lfnet.io.dicom_series`
  finds the series under a folder;
- :mod:`lfnet.io.invesalius` — InVesalius ``.inv3`` projects (Debian ``invesalius-examples``);
- :mod:`lfnet.io.tf_files` — ParaView colour-map/opacity presets (JSON) and Inviwo ``.itf`` transfer functions;
- :mod:`lfnet.io.orientation` — array axes to lfnet's world axes, shared by every reader;
- :mod:`lfnet.io.ome_zarr` — OME-Zarr pyramids in (:mod:`~lfnet.io.ome_zarr.read`: levels, regions, a cache of
  decoded chunks) and out (:mod:`~lfnet.io.ome_zarr.write`: :func:`write_ome_zarr`, ``lfnet-convert``);
- :mod:`lfnet.io.lod` — the level and region a camera's views need, read within a memory budget
  (:func:`~lfnet.io.lod.read_level`).

:func:`lfnet.volume.load_volume` dispatches to these readers; call them directly only for finer control.
"""

__all__ = ["write_ome_zarr"]


def __getattr__(name: str):
    # lfnet.io.write_ome_zarr (DESIGN §8), loaded on first use: zarr is imported only by what reads or writes OME-Zarr
    if name == "write_ome_zarr":
        from lfnet.io.ome_zarr.write import write_ome_zarr

        return write_ome_zarr
    raise AttributeError(f"module 'lfnet.io' has no attribute {name!r}")
