"""Transfer functions saved by other tools: ParaView presets (JSON) and Inviwo ``.itf`` files.

**ParaView** (``.json``, what *Save as preset* / *Export* writes): a list of presets (or one), each a dict with

- ``RGBPoints``: flat ``[x0, r0, g0, b0, x1, ...]`` — colour control points in *data* units;
- ``Points`` (optional): flat ``[x0, a0, mid0, sharp0, ...]`` — the scalar-opacity function; the midpoint and
  sharpness of a point shape the segment to the next point (VTK's ``vtkPiecewiseFunction`` semantics). Without
  ``Points`` opacity ramps linearly from 0 to 1 over the colour range, as ParaView's default;
- ``ColorSpace``: ``RGB`` (exact), ``HSV``, ``Lab``/``CIELAB``, ``Diverging`` (Moreland) or ``Step``; non-RGB
  spaces are sampled 32 times per segment into lfnet's RGB-linear TF.

The first preset with ``RGBPoints`` is read. Its data values go through the volume's
:class:`~lfnet.io.intensity.IntensityMapping` (so a CT preset in HU lands on the same tissue); with
``rescale=True`` the preset's own range is stretched over [0, 1] instead (ParaView's stock colour maps,
which are meant to be rescaled to the data range).

**Inviwo** (``.itf``, XML; ``<InviwoWorkspace version="2|3">`` or ``<InviwoTransferFunction>``): ``maskMin``,
``maskMax``, ``type`` (0 = *relative* positions in [0, 1], 1 = *absolute* data values) and a list of points,
``<Point><pos content="x"/><rgba x= y= z= w=/></Point>`` (older files: ``dataPoints``/``point``, newer:
``TFPrimitives``/``TFPrimitive``). Relative positions are taken as lfnet's normalised intensity (Inviwo's own
data range is not stored in the file); absolute ones go through the mapping. Outside ``[maskMin, maskMax]``
opacity is 0, as in Inviwo.

Opacity is used as lfnet's opacity per unit distance (one voxel); the seed tools correct opacity with their
own reference step, so an imported TF can look slightly denser or lighter than in its tool.

Every problem is one ``ValueError`` line naming the file.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["read_inviwo_itf", "read_paraview_json", "read_transfer_function"]

_SUBDIVISIONS = 32


class TFPoints(NamedTuple):
    """A file's control points in data units: what :meth:`lfnet.transfer.TransferFunction.from_file` builds the
    TF from (``TransferFunction.from_data_points(values, rgba, mapping=mapping, name=name)``). Plain data, so
    this module does not depend on :mod:`lfnet.transfer`."""

    values: np.ndarray
    rgba: np.ndarray
    mapping: object
    name: str


def read_transfer_function(path, mapping=None, rescale: bool = False) -> TFPoints:
    """Read ``.json`` (ParaView) or ``.itf``/``.xml`` (Inviwo) into control points in data units.

    Args:
        path: the file.
        mapping: the volume's intensity mapping (``volume.meta["intensity"]``); ``None``: data values are
            already normalised intensities in [0, 1].
        rescale: (ParaView) stretch the preset's own value range over [0, 1] instead of using ``mapping``.

    Raises:
        FileNotFoundError: when the file is missing.
        ValueError: for an unknown suffix or a malformed file (one line naming the file).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"transfer-function file not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".json":
        return read_paraview_json(path, mapping=mapping, rescale=rescale)
    if suffix in (".itf", ".xml"):
        return read_inviwo_itf(path, mapping=mapping)
    raise ValueError(
        f"{path}: unsupported transfer-function file {suffix!r}; expected .json (ParaView) or .itf (Inviwo)"
    )


# ---------------------------------------------------------------------------------------------- ParaView
def _flat(values, width: int, key: str, path: Path) -> np.ndarray:
    if not isinstance(values, list) or not values or len(values) % width:
        raise ValueError(f"{path}: {key} must be a flat list of {width}-tuples; got {len(values or [])} numbers")
    try:
        arr = np.asarray(values, dtype=np.float64).reshape(-1, width)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {key} holds non-numbers") from None
    if not np.isfinite(arr).all():
        raise ValueError(f"{path}: {key} holds NaN or infinite values")
    if np.any(np.diff(arr[:, 0]) < 0):
        raise ValueError(f"{path}: {key} positions must be non-decreasing")
    return arr


def _opacity_segment(t: np.ndarray, y1: float, y2: float, mid: float, sharp: float) -> np.ndarray:
    """VTK's piecewise-function segment with a midpoint and sharpness (``t`` in [0, 1])."""
    mid = min(max(mid, 1e-5), 1 - 1e-5)
    x = np.where(t < mid, 0.5 * t / mid, 0.5 + 0.5 * (t - mid) / (1.0 - mid))
    if sharp > 0.99:
        return np.where(x < 0.5, y1, y2)
    if sharp < 0.01:
        return y1 + x * (y2 - y1)
    p = 1.0 + 10.0 * sharp
    x = np.where(x < 0.5, 0.5 * (2 * x) ** p, np.where(x > 0.5, 1.0 - 0.5 * (2 * (1 - x)) ** p, x))
    xx, xxx = x * x, x * x * x
    h1, h2, h3, h4 = 2 * xxx - 3 * xx + 1, -2 * xxx + 3 * xx, xxx - 2 * xx + x, xxx - xx
    tangent = (1.0 - sharp) * (y2 - y1)
    val = h1 * y1 + h2 * y2 + (h3 + h4) * tangent
    return np.clip(val, min(y1, y2), max(y1, y2))


def _opacity_at(pts: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """Evaluate ParaView ``Points`` (x, y, mid, sharp) at ``xs`` (clamped outside)."""
    out = np.interp(xs, pts[:, 0], pts[:, 1])
    for k in range(len(pts) - 1):
        x1, y1, mid, sharp = pts[k]
        x2, y2 = pts[k + 1, 0], pts[k + 1, 1]
        if x2 <= x1 or (abs(mid - 0.5) < 1e-9 and sharp < 0.01):
            continue
        sel = (xs >= x1) & (xs <= x2)
        out[sel] = _opacity_segment((xs[sel] - x1) / (x2 - x1), y1, y2, mid, sharp)
    return out


def _srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    from skimage.color import rgb2lab

    return rgb2lab(np.clip(rgb, 0, 1).reshape(-1, 1, 3)).reshape(-1, 3)


def _lab_to_srgb(lab: np.ndarray) -> np.ndarray:
    from skimage.color import lab2rgb

    return np.clip(lab2rgb(lab.reshape(-1, 1, 3)).reshape(-1, 3), 0, 1)


def _diverging(c1: np.ndarray, c2: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Moreland's diverging interpolation in Msh space (2009), as VTK's ``Diverging`` colour space."""

    def to_msh(rgb):
        lab = _srgb_to_lab(rgb[None])[0]
        m = float(np.linalg.norm(lab))
        s = math.acos(lab[0] / m) if m > 0 else 0.0
        h = math.atan2(lab[2], lab[1])
        return np.array([m, s, h])

    def to_rgb(msh):
        m, s, h = msh[:, 0], msh[:, 1], msh[:, 2]
        lab = np.stack([m * np.cos(s), m * np.sin(s) * np.cos(h), m * np.sin(s) * np.sin(h)], axis=1)
        return _lab_to_srgb(lab)

    def adjust_hue(msh, m_unsat):
        m, s, h = msh
        if m >= m_unsat - 0.1:
            return h
        spin = s * math.sqrt(m_unsat**2 - m**2) / (m * math.sin(s))
        return h + spin if h > -math.pi / 3 else h - spin

    out = np.empty((len(t), 3))
    for i, tt in enumerate(t):
        a, b = to_msh(c1), to_msh(c2)
        dh = abs((a[2] - b[2] + math.pi) % (2 * math.pi) - math.pi)
        if a[1] > 0.05 and b[1] > 0.05 and dh > math.pi / 3:
            m_mid = max(a[0], b[0], 88.0)
            if tt < 0.5:
                b, tt = np.array([m_mid, 0.0, 0.0]), 2 * tt
            else:
                a, tt = np.array([m_mid, 0.0, 0.0]), 2 * tt - 1
        if a[1] < 0.05 and b[1] > 0.05:
            a[2] = adjust_hue(b, a[0])
        elif b[1] < 0.05 and a[1] > 0.05:
            b[2] = adjust_hue(a, b[0])
        out[i] = to_rgb(((1 - tt) * a + tt * b)[None])[0]
    return out


def _interp_colours(rgb_pts: np.ndarray, space: str, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Colour control points → dense (x, rgb) in RGB-linear form for the given colour space."""
    xs, cs = rgb_pts[:, 0], rgb_pts[:, 1:4]
    key = space.lower()
    if key == "rgb" or len(xs) == 1:
        return xs, cs
    if key not in ("hsv", "lab", "cielab", "diverging", "step"):
        raise ValueError(f"{path}: unsupported ColorSpace {space!r} (RGB, HSV, Lab, Diverging, Step)")
    out_x, out_c = [xs[0]], [cs[0]]
    for k in range(len(xs) - 1):
        x1, x2, c1, c2 = xs[k], xs[k + 1], cs[k], cs[k + 1]
        if x2 <= x1:
            out_x.append(x2)
            out_c.append(c2)
            continue
        if key == "step":  # constant colour up to the next point
            out_x += [x2, x2]
            out_c += [c1, c2]
            continue
        t = np.linspace(0, 1, _SUBDIVISIONS + 1)[1:]
        if key == "hsv":
            import colorsys

            h1, h2 = colorsys.rgb_to_hsv(*c1), colorsys.rgb_to_hsv(*c2)
            dh = h2[0] - h1[0]
            if abs(dh) > 0.5:  # the short way round the hue circle (VTK's HSVWrap)
                dh -= math.copysign(1.0, dh)
            seg = np.array(
                [
                    colorsys.hsv_to_rgb(
                        (h1[0] + u * dh) % 1.0, h1[1] + u * (h2[1] - h1[1]), h1[2] + u * (h2[2] - h1[2])
                    )
                    for u in t
                ]
            )
        elif key in ("lab", "cielab"):
            l1, l2 = _srgb_to_lab(c1[None])[0], _srgb_to_lab(c2[None])[0]
            seg = _lab_to_srgb((1 - t)[:, None] * l1 + t[:, None] * l2)
        else:
            seg = _diverging(c1, c2, t)
        out_x += list(x1 + t * (x2 - x1))
        out_c += list(seg)
    return np.asarray(out_x), np.asarray(out_c)


def read_paraview_json(path, mapping=None, rescale: bool = False):
    """Read a ParaView colour-map/opacity preset (see the module docstring)."""
    from lfnet.io.intensity import IntensityMapping

    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a ParaView preset (invalid JSON: {exc})") from None
    presets = doc if isinstance(doc, list) else [doc]
    preset = next((p for p in presets if isinstance(p, dict) and "RGBPoints" in p), None)
    if preset is None:
        raise ValueError(f"{path}: no ParaView preset with RGBPoints found")
    rgb = _flat(preset["RGBPoints"], 4, "RGBPoints", path)
    if rgb[:, 1:].min() < 0 or rgb[:, 1:].max() > 1:
        raise ValueError(f"{path}: RGBPoints colours must lie in [0, 1]")
    if "Points" in preset:
        opa = _flat(preset["Points"], 4, "Points", path)
        if opa[:, 1].min() < 0 or opa[:, 1].max() > 1:
            raise ValueError(f"{path}: Points opacities must lie in [0, 1]")
    else:  # ParaView's default scalar opacity: a ramp over the colour range
        opa = np.array([[rgb[0, 0], 0.0, 0.5, 0.0], [rgb[-1, 0], 1.0, 0.5, 0.0]])
    cx, cc = _interp_colours(rgb, str(preset.get("ColorSpace", "RGB")), path)
    xs = np.union1d(cx, opa[:, 0])
    sharp = (np.abs(opa[:-1, 2] - 0.5) > 1e-9) | (opa[:-1, 3] >= 0.01)
    for k in np.flatnonzero(sharp):  # sample curved opacity segments
        xs = np.union1d(xs, np.linspace(opa[k, 0], opa[k + 1, 0], _SUBDIVISIONS + 1))
    # colours at every position (steps kept: a repeated position takes both sides)
    xs_all, colours = _merge_steps(cx, cc, xs)
    alpha = _opacity_at(opa, xs_all)
    rgba = np.concatenate([colours, alpha[:, None]], axis=1)
    name = str(preset.get("Name", path.stem))
    if rescale:
        lo, hi = float(xs_all[0]), float(xs_all[-1])
        mapping = IntensityMapping("minmax", lo, hi) if hi > lo else None
    return TFPoints(xs_all, rgba, mapping, name)


def _merge_steps(cx: np.ndarray, cc: np.ndarray, xs: np.ndarray):
    """Positions ``xs`` plus the repeated colour positions, each with its colour (steps preserved)."""
    out_x, out_c = [], []
    reps = {float(v) for v, n in zip(*np.unique(cx, return_counts=True)) if n > 1}
    for x in xs:
        if float(x) in reps:
            idx = np.flatnonzero(cx == x)
            for i in idx:
                out_x.append(x)
                out_c.append(cc[i])
        else:
            out_x.append(x)
            out_c.append([np.interp(x, cx, cc[:, c]) for c in range(3)])
    return np.asarray(out_x), np.asarray(out_c)


# ---------------------------------------------------------------------------------------------- Inviwo
_POINT_LISTS = (("Points", "Point"), ("TFPrimitives", "TFPrimitive"), ("dataPoints", "point"))


def _content(root, tag: str, default: float, path: Path) -> float:
    el = root.find(tag)
    if el is None:
        return default
    try:
        return float(el.get("content"))
    except (TypeError, ValueError):
        raise ValueError(f"{path}: <{tag}> has no numeric content") from None


def read_inviwo_itf(path, mapping=None):
    """Read an Inviwo transfer function (see the module docstring)."""

    path = Path(path)
    try:
        root = ET.fromstring(path.read_bytes())
    except ET.ParseError as exc:
        raise ValueError(f"{path}: not an Inviwo transfer function (XML error: {exc})") from None
    if root.tag not in ("InviwoWorkspace", "InviwoTransferFunction"):
        raise ValueError(f"{path}: not an Inviwo transfer function (root element <{root.tag}>)")
    absolute = int(_content(root, "type", 0.0, path)) == 1
    points = None
    for outer, inner in _POINT_LISTS:
        container = root.find(outer)
        if container is not None:
            points = container.findall(inner)
            break
    if not points:
        raise ValueError(f"{path}: no transfer-function points (<Points><Point>...) found")
    xs, cs = [], []
    for i, pt in enumerate(points):
        pos, col = pt.find("pos"), pt.find("rgba")
        if pos is None or col is None:
            raise ValueError(f"{path}: point {i} lacks <pos> or <rgba>")
        try:
            x = float(pos.get("content") if pos.get("content") is not None else pos.get("x"))
            c = [float(col.get(k)) for k in ("x", "y", "z", "w")]
        except (TypeError, ValueError):
            raise ValueError(f"{path}: point {i} has non-numeric position or colour") from None
        xs.append(x)
        cs.append(c)
    order = np.argsort(xs, kind="stable")
    x = np.asarray(xs)[order]
    c = np.asarray(cs)[order]
    if not (np.isfinite(x).all() and np.isfinite(c).all()):
        raise ValueError(f"{path}: NaN or infinite values in the points")
    if c.min() < 0 or c.max() > 1:
        raise ValueError(f"{path}: rgba values must lie in [0, 1]")
    if not absolute and (x.min() < 0 or x.max() > 1):
        raise ValueError(f"{path}: relative positions must lie in [0, 1]; got [{x.min():.4g}, {x.max():.4g}]")
    lo_default, hi_default = (-np.inf, np.inf) if absolute else (0.0, 1.0)
    mask_lo = _content(root, "maskMin", lo_default, path)
    mask_hi = _content(root, "maskMax", hi_default, path)
    x, c = _apply_mask(x, c, mask_lo, mask_hi)
    name = path.stem
    if absolute:
        return TFPoints(x, c, mapping, name)
    return TFPoints(x, c, None, name)


def _apply_mask(x: np.ndarray, c: np.ndarray, lo: float, hi: float):
    """Opacity 0 outside ``[lo, hi]``: step points at the mask's ends, alpha zeroed beyond them."""

    def at(v):
        return np.asarray([np.interp(v, x, c[:, k]) for k in range(4)])

    xs, cs, order_key = list(x), list(c), [0] * len(x)
    if np.isfinite(lo) and lo > x[0]:
        xs += [lo, lo]
        cs += [at(lo) * [1, 1, 1, 0], at(lo)]
        order_key += [-2, -1]  # before any original point at lo
    if np.isfinite(hi) and hi < x[-1]:
        xs += [hi, hi]
        cs += [at(hi), at(hi) * [1, 1, 1, 0]]
        order_key += [1, 2]  # after any original point at hi
    xs_arr = np.asarray(xs, dtype=np.float64)
    order = np.lexsort((np.asarray(order_key), xs_arr))
    xs_arr = xs_arr[order]
    cs_arr = np.asarray(cs, dtype=np.float64)[order]
    cs_arr[(xs_arr < lo) | (xs_arr > hi), 3] = 0.0
    return xs_arr, cs_arr
