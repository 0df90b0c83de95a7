"""Peer renderers: established volume renderers driven with lfnet's scene, for agreement and speed checks.

Each peer is an optional dependency (``pip install -e .[peer]``) imported lazily inside its function, so
importing :mod:`lfnet.peer` never needs it. VTK's: :mod:`.vtk_renderer` (the scene in VTK's ray caster) through
:mod:`.vtk_offscreen` (its modules and an offscreen window).
"""

from __future__ import annotations

from .vtk_renderer import OffscreenUnavailable, VtkResult, offscreen_backend, psnr, render_vtk

__all__ = ["OffscreenUnavailable", "VtkResult", "offscreen_backend", "psnr", "render_vtk"]
