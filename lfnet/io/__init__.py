"""Readers for real studies and the files users bring along.

- :mod:`lfnet.io.readers` — the volume files (NumPy, NIfTI, NRRD, MetaImage; DICOM and ``.inv3`` through the modules
  below) as raw voxels in world axes (:func:`~lfnet.io.readers.read_raw`);
- :mod:`lfnet.io.intensity` — modality detection (CT vs MR) and the raw → [0, 1] intensity mapping;
- :mod:`lfnet.io.dicom` — DICOM series (a folder of slices) and multi-frame files;
- :mod:`lfnet.io.invesalius` — InVesalius ``.inv3`` projects (Debian ``invesalius-examples``);
- :mod:`lfnet.io.tf_files` — ParaView colour-map/opacity presets (JSON) and Inviwo ``.itf`` transfer functions;
- :mod:`lfnet.io.orientation` — array axes to lfnet's world axes, shared by every reader.

:func:`lfnet.volume.load_volume` dispatches to these readers; call them directly only for finer control.
"""
