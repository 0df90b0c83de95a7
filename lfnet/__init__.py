"""lfnet: light fields of volume data by ray-casting one view, depth heuristics and backward warping.

The public API (DESIGN §7; ``docs/api.md``)::

    import lfnet, numpy as np
    volume = lfnet.Volume.from_array(np.load("head.npy"), spacing=(1.0, 0.9, 0.9))
    camera = lfnet.LightFieldCamera(rows=8, cols=8, width=256, height=256)
    result = lfnet.synthesise(volume, lfnet.TransferFunction.preset("mr_default"), camera)
    result.save("out")   # the files lfnet-synth writes
    result               # in Jupyter: drag through the views

Volumes: :func:`load_volume` (any file lfnet reads) or :meth:`Volume.from_array` (numpy, torch, nibabel images,
``pyvista.ImageData``). Scene: :class:`TransferFunction`, :class:`LightFieldCamera` (or :func:`lkg_camera`, a
Looking Glass display's sweep). Work: :func:`synthesise` (→ :class:`SynthesisResult`, options in
:class:`SynthesisSettings`) and :func:`render` (every view ray-cast, → :class:`RenderResult`, options in
:class:`RenderSettings`). Everything else lives in the subpackages.

The names load on first use (``import lfnet`` does not import torch); ``lfnet.render`` is the subpackage
:mod:`lfnet.render`, which can be called as its function :func:`lfnet.render.render`.
"""

import os as _os

# torch and the numba kernels each keep an OpenMP thread pool; with the default (active) wait policy the
# idle pool spins and steals the cores from the other one — measured 104 ms vs 29 ms per 256² view on
# 2 cores. Passive waiting costs microseconds per parallel region. Set before torch/numba load libgomp.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

__version__ = "0.1.0"

#: public name → the module that defines it (loaded on first access)
_PUBLIC = {
    "LightFieldCamera": "lfnet.camera",
    "RenderResult": "lfnet.render",
    "RenderSettings": "lfnet.render",
    "SynthesisResult": "lfnet.synthesis.result",
    "SynthesisSettings": "lfnet.synthesis.settings",
    "TransferFunction": "lfnet.transfer",
    "Volume": "lfnet.volume",
    "lkg_camera": "lfnet.display.looking_glass",
    "load_volume": "lfnet.volume",
    "render": None,  # the subpackage itself: callable (lfnet/render/__init__.py), so no import can shadow it
    "synthesise": "lfnet.synthesis.pipeline",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'lfnet' has no attribute {name!r}")
    import importlib

    module = _PUBLIC[name]
    value = importlib.import_module(f"lfnet.{name}" if module is None else module)
    if module is not None:
        value = getattr(value, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
