"""VTK without a display: its modules imported on demand (vtk is an optional peer dependency) and an offscreen
OpenGL render window from the first class that can create a context (EGL, then OSMesa). :mod:`.vtk_renderer` renders
through it.
"""

from __future__ import annotations

import os

__all__ = ["OffscreenUnavailable", "import_vtk", "make_window", "offscreen_backend"]

_INSTALL_HINT = "vtk is not installed; it is an optional peer dependency: pip install -e .[peer]"
# Offscreen window classes to try, in order (VTK >= 9.4 calls the OSMesa window vtkOSOpenGLRenderWindow)
_WINDOW_CLASSES = ("vtkEGLRenderWindow", "vtkOSOpenGLRenderWindow", "vtkOSMesaRenderWindow")


class OffscreenUnavailable(RuntimeError):
    """Neither EGL nor OSMesa could create an offscreen OpenGL context."""


def import_vtk() -> dict:
    """Import the VTK modules the renderer needs (lazily: vtk is optional), EGL being the default window."""
    # must precede the first import of vtk's rendering modules: it picks the default OpenGL window class
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    try:
        import vtkmodules.vtkRenderingOpenGL2 as gl
        import vtkmodules.vtkRenderingVolumeOpenGL2  # noqa: F401  (registers the ray-cast image display)
        from vtkmodules import vtkCommonCore, vtkCommonDataModel, vtkRenderingCore, vtkRenderingVolume
        from vtkmodules.util import numpy_support
    except ImportError as exc:
        raise ImportError(_INSTALL_HINT) from exc
    return {
        "gl": gl,
        "core": vtkCommonCore,
        "data": vtkCommonDataModel,
        "rendering": vtkRenderingCore,
        "volume": vtkRenderingVolume,
        "np": numpy_support,
    }


def make_window(vtk: dict, width: int, height: int):
    """An offscreen render window from the first class that can create a context (EGL, then OSMesa)."""
    tried = []
    for name in _WINDOW_CLASSES:
        cls = getattr(vtk["gl"], name, None)
        if cls is None:
            tried.append(f"{name}: not in this vtk build")
            continue
        win = cls()
        win.SetOffScreenRendering(1)
        try:
            ok = bool(win.SupportsOpenGL())
        except Exception as exc:  # a wrapped VTK error: record it and try the next class
            tried.append(f"{name}: {type(exc).__name__}: {exc}")
            continue
        if ok:
            win.SetSize(width, height)
            win.SetMultiSamples(0)
            return win, name
        tried.append(f"{name}: cannot create an OpenGL context")
    raise OffscreenUnavailable("no offscreen OpenGL context for VTK (" + "; ".join(tried) + ")")


def offscreen_backend() -> str:
    """The offscreen window class VTK can use here (e.g. ``"vtkEGLRenderWindow"``).

    Raises:
        ImportError: when vtk is not installed (with the install hint).
        OffscreenUnavailable: when neither EGL nor OSMesa gives a context.
    """
    vtk = import_vtk()
    win, name = make_window(vtk, 8, 8)
    win.Finalize()
    return name
