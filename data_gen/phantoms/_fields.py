"""Shared, vectorised building blocks of the procedural phantoms.

Coordinates are *normalised units*: the volume box spans ``[-e_i, e_i]`` along array axis ``i`` (first to last
voxel centre, like :class:`lfnet.volume.Volume`), with ``max(e) = 1``. Axes are ``(z, y, x)`` = ``(D, H, W)``.
A :class:`Frame` maps that box to a *subject frame* (rotated, scaled and shifted per seed) in which the
anatomy is designed, so one anatomical description yields differently sized and posed subjects.

Shapes are described by approximate signed distances (negative inside) and turned into soft masks with a
linear partial-volume ramp one voxel wide; tissues are composited back to front with :func:`paint`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Array = np.ndarray
F32 = np.float32


def check_shape(shape: Sequence[int]) -> tuple[int, int, int]:
    """Validate a ``(D, H, W)`` shape: three integers, each at least 8.

    Raises:
        ValueError: for anything else.
    """
    try:
        dims = tuple(shape)
    except TypeError:
        dims = ()
    ok = len(dims) == 3 and all(isinstance(n, int | np.integer) and not isinstance(n, bool) for n in dims)
    if not ok or min(int(n) for n in dims) < 8:
        raise ValueError(f"shape must be three integers (D, H, W), each >= 8; got {shape!r}")
    return tuple(int(n) for n in dims)  # type: ignore[return-value]


def box_geometry(
    shape: tuple[int, int, int], aspect: Sequence[float]
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Half extents and voxel spacing that give the physical box the phantom's natural ``aspect``.

    Args:
        shape: ``(D, H, W)``.
        aspect: physical side lengths ``(z, y, x)`` of the natural box, any scale.

    Returns:
        ``(half_extent, spacing)``: half extents in normalised units (longest = 1) and a spacing whose
        smallest component is 1 (isotropic ``(1, 1, 1)`` when the shape already has the natural aspect).
    """
    a = np.asarray(aspect, np.float64)
    half = a / a.max()
    sp = half / (np.asarray(shape, np.float64) - 1.0)
    sp = np.round(sp / sp.min(), 6)
    return tuple(float(v) for v in half), tuple(float(v) for v in sp)  # type: ignore[return-value]


def rotation(angles_deg: Sequence[float]) -> Array:
    """Rotation matrix (acting on ``(z, y, x)`` vectors) from angles about the x, y and z axes, in degrees."""
    ax, ay, az = np.deg2rad(np.asarray(angles_deg, np.float64))
    rx = np.array([[np.cos(ax), -np.sin(ax), 0], [np.sin(ax), np.cos(ax), 0], [0, 0, 1]])  # z-y plane
    ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])  # z-x plane
    rz = np.array([[1, 0, 0], [0, np.cos(az), -np.sin(az)], [0, np.sin(az), np.cos(az)]])  # y-x plane
    return rz @ ry @ rx


def random_rotation(rng: np.random.Generator, max_deg: float) -> tuple[Array, Array]:
    """A small random rotation (each axis angle uniform in ``±max_deg``): ``(matrix, angles_deg)``."""
    ang = rng.uniform(-max_deg, max_deg, 3)
    return rotation(ang), ang


class Frame:
    """Voxel-centre coordinates of a volume and the seeded subject frame inside it.

    A subject point ``q`` sits at array-frame point ``p = rot @ (scale * q) + shift``.

    Args:
        shape: ``(D, H, W)``.
        half: half extents ``(e_z, e_y, e_x)`` of the box in normalised units.
        rot: ``3×3`` rotation; scale: per-axis subject scale ``(z, y, x)``; shift: ``(z, y, x)`` offset.
    """

    def __init__(self, shape, half, rot=None, scale=(1.0, 1.0, 1.0), shift=(0.0, 0.0, 0.0)) -> None:
        self.shape = tuple(shape)
        self.half = np.asarray(half, np.float64)
        self.axes = [np.linspace(-e, e, n).astype(F32) for e, n in zip(self.half, self.shape)]
        self.step = 2.0 * self.half / (np.asarray(self.shape) - 1.0)
        self.h = float(self.step.min())  # partial-volume ramp width in the array frame
        self.rot = np.eye(3) if rot is None else np.asarray(rot, np.float64)
        self.scale = np.asarray(scale, np.float64)
        self.shift = np.asarray(shift, np.float64)
        self.h_subj = self.h / float(self.scale.mean())  # the same ramp measured in subject units
        self._inv = (self.rot / self.scale[None, :]).T  # q = inv @ (p - shift)
        self._full: tuple[Array, Array, Array] | None = None

    def to_array(self, q: Array) -> Array:
        """Subject points ``(..., 3)`` → array-frame points."""
        return (np.asarray(q) * self.scale) @ self.rot.T + self.shift

    def coords(self, sl: tuple[slice, slice, slice] | None = None) -> tuple[Array, Array, Array]:
        """Subject coordinates ``(qz, qy, qx)`` of every voxel (of the box ``sl``), each ``D×H×W`` float32."""
        if sl is None and self._full is not None:
            return self._full
        ax = [a if sl is None else a[s] for a, s in zip(self.axes, sl or (slice(None),) * 3)]
        out = []
        for i in range(3):
            m, b = self._inv[i].astype(F32), F32(-self._inv[i] @ self.shift)
            out.append(
                (m[0] * ax[0] + b)[:, None, None] + (m[1] * ax[1])[None, :, None] + (m[2] * ax[2])[None, None, :]
            )
        res = tuple(out)
        if sl is None:
            self._full = res  # type: ignore[assignment]
        return res  # type: ignore[return-value]

    def box_array(self, lo: Array, hi: Array) -> tuple[slice, slice, slice] | None:
        """Index slices covering the array-frame box ``[lo, hi]`` (``None`` when it misses the volume)."""
        sl = []
        for i in range(3):
            i0 = int(np.floor((lo[i] + self.half[i]) / self.step[i]))
            i1 = int(np.ceil((hi[i] + self.half[i]) / self.step[i])) + 1
            i0, i1 = max(i0, 0), min(i1, self.shape[i])
            if i1 <= i0:
                return None
            sl.append(slice(i0, i1))
        return tuple(sl)  # type: ignore[return-value]

    def box(self, center: Sequence[float], radius: float) -> tuple[slice, slice, slice] | None:
        """Slices covering a subject-frame sphere (plus a two-voxel margin for the soft edge)."""
        c = self.to_array(np.asarray(center, np.float64))
        r = radius * float(self.scale.max()) + 2.0 * self.h
        return self.box_array(c - r, c + r)


def soft(sd: Array, h: float) -> Array:
    """Soft mask of a signed distance: 1 inside, 0 outside, a linear partial-volume ramp ``h`` wide."""
    m = np.multiply(sd, F32(-1.0 / h), dtype=F32)
    m += F32(0.5)
    return np.clip(m, 0.0, 1.0, out=m)


def paint(img: Array, mask: Array, value: float, sl: tuple[slice, ...] | None = None) -> None:
    """Composite a tissue of intensity ``value`` with coverage ``mask`` over ``img`` (in place)."""
    view = img if sl is None else img[sl]
    view += mask * (F32(value) - view)


def ellipsoid_sd(q: Sequence[Array], center: Sequence[float], axes: Sequence) -> Array:
    """First-order signed distance to an axis-aligned ellipsoid (or ellipse/elliptic cylinder in 2-D).

    ``(|u| - 1) / |∇|u||`` with ``u = (q - center) / axes``: exact on the surface, a smooth distance-like field
    elsewhere. An axis may be a pair ``(negative side, positive side)`` for an egg-shaped body.

    Args:
        q: coordinate arrays (broadcastable), one per axis.
        center, axes: per-axis centre and semi-axes.
    """
    qq = gg = None
    a_max = 0.0
    for qi, ci, ai in zip(q, center, axes):
        if np.ndim(ai) == 0:
            inv: Array | float = 1.0 / float(ai)
            a_max = max(a_max, float(ai))
            u = (qi - F32(ci)) * F32(inv)
        else:
            lo, hi = float(ai[0]), float(ai[1])
            a_max = max(a_max, lo, hi)
            d = qi - F32(ci)
            inv = np.where(d < 0, F32(1.0 / lo), F32(1.0 / hi))
            u = d * inv
        u2 = u * u
        g2 = u2 * (inv * inv)
        qq = u2 if qq is None else qq + u2
        gg = g2 if gg is None else gg + g2
    r = np.sqrt(qq)
    grad = np.sqrt(gg) / np.maximum(r, F32(1e-6))
    grad = np.maximum(grad, F32(1.0 / a_max), out=grad)  # |∇|u|| >= 1 / largest semi-axis; fixes the centre
    return ((r - F32(1.0)) / grad).astype(F32, copy=False)


def rotated(q: Sequence[Array], center: Sequence[float], rot: Array) -> tuple[Array, Array, Array]:
    """Coordinates of ``q`` in a body frame centred at ``center`` whose axes are the columns of ``rot``."""
    d = [qi - F32(ci) for qi, ci in zip(q, center)]
    return tuple(sum(F32(rot[j, i]) * d[j] for j in range(3)) for i in range(3))  # type: ignore[return-value]


def smin(a: Array, b: Array, k: float) -> Array:
    """Polynomial smooth minimum (smooth union of signed distances) with blend radius ``k``."""
    h = np.maximum(F32(k) - np.abs(a - b), F32(0.0)) * F32(1.0 / k)
    return np.minimum(a, b) - h * h * F32(k * 0.25)


def smax(a: Array, b: Array, k: float) -> Array:
    """Smooth maximum (smooth intersection of signed distances)."""
    return -smin(-a, -b, k)


def _basis(coord: Array, lam: float, half: float, deriv: bool) -> tuple[Array, Array | None]:
    """Gaussian RBF basis ``(n, cells)`` on one axis, rows normalised to unit energy (unit-variance noise)."""
    n_cells = int(np.ceil(2.0 * half / lam)) + 4
    mu = -half - 2.0 * lam + lam * np.arange(n_cells)
    sig = 0.6 * lam
    t = (coord[:, None].astype(np.float64) - mu[None, :]) / sig
    m = np.exp(-0.5 * t * t)
    norm = np.sqrt((m * m).sum(1, keepdims=True))
    if not deriv:
        return (m / norm).astype(F32), None
    dm = -t / sig * m
    dnorm = (m * dm).sum(1, keepdims=True) / norm
    return (m / norm).astype(F32), (dm / norm - m * dnorm / norm**2).astype(F32)


def noise_cells(half: Sequence[float], lam: float) -> tuple[int, int, int]:
    """Random-grid size of :func:`smooth_noise` (depends on the box and wavelength only, not the shape)."""
    return tuple(int(np.ceil(2.0 * e / lam)) + 4 for e in half)  # type: ignore[return-value]


def smooth_noise(rng: np.random.Generator, where, lam: float, grad: bool = False):
    """Band-limited Gaussian noise (unit variance, feature size ~``lam``) on a regular grid.

    A random grid of cells ``lam`` apart is expanded with separable Gaussian bases, i.e. three small matrix
    products instead of an FFT. The random draws depend on ``lam`` and the box only, so one seed gives the
    same pattern at every resolution.

    Args:
        rng: random generator.
        where: a :class:`Frame` (the volume grid) or ``(axes, half)``: three 1-D coordinate arrays centred on
            0 and the half extents of the box they span.
        lam: feature size in the units of the coordinates.
        grad: also return the gradient.

    Returns:
        ``len(az)×len(ay)×len(ax)`` float32 field; with ``grad=True`` also its gradient ``(gz, gy, gx)``.
    """
    axes, half = (where.axes, where.half) if isinstance(where, Frame) else where
    g = rng.standard_normal(noise_cells(half, lam)).astype(F32)
    (mz, dz), (my, dy), (mx, dx) = (_basis(a, lam, e, grad) for a, e in zip(axes, half))
    (D, H, W), (cz, cy, _) = (len(a) for a in axes), g.shape

    def expand(bz: Array, by: Array, bx: Array) -> Array:
        t = (g.reshape(cz * cy, -1) @ bx.T).reshape(cz, cy, W)
        t = by @ t  # (cz, H, W)
        return (bz @ t.reshape(cz, H * W)).reshape(D, H, W)

    field = expand(mz, my, mx)
    if not grad:
        return field
    return field, (expand(dz, my, mx), expand(mz, dy, mx), expand(mz, my, dx))


def sample(grid: Array, lo: Sequence[float], step: Sequence[float], pts: Sequence[Array]) -> Array:
    """Trilinear interpolation of a 3-D ``grid`` (first node at ``lo``, node spacing ``step``) at points.

    Args:
        pts: ``(z, y, x)`` coordinate arrays of one shape; points outside the grid are clamped to it.

    Returns:
        float32 array of the points' shape.
    """
    n = grid.shape
    base = None
    fr = []
    strides = (n[1] * n[2], n[2], 1)
    for i in range(3):
        t = np.clip((pts[i] - F32(lo[i])) * F32(1.0 / step[i]), 0.0, n[i] - 1.001)
        i0 = t.astype(np.intp)
        fr.append((t - i0).astype(F32))
        base = i0 * strides[i] if base is None else base + i0 * strides[i]
    g = grid.ravel()

    def lerp(a: Array, b: Array, f: Array) -> Array:
        return a + f * (b - a)

    sz, sy = strides[0], strides[1]
    c00 = lerp(g[base], g[base + 1], fr[2])
    c01 = lerp(g[base + sy], g[base + sy + 1], fr[2])
    c10 = lerp(g[base + sz], g[base + sz + 1], fr[2])
    c11 = lerp(g[base + sz + sy], g[base + sz + sy + 1], fr[2])
    return lerp(lerp(c00, c01, fr[1]), lerp(c10, c11, fr[1]), fr[0])


def bias_field(rng: np.random.Generator, frame: Frame, amplitude: float) -> Array:
    """Smooth multiplicative MRI bias (coil sensitivity) field, ``≈ 1 ± amplitude`` over the volume."""
    n = smooth_noise(rng, frame, 0.9)
    return np.exp(n * F32(0.5 * amplitude))


def rician(img: Array, sigma: float, rng: np.random.Generator) -> Array:
    """Rician magnitude noise ``|img + n1 + i n2|``, ``n ~ N(0, sigma²)`` (a Rayleigh floor in the air)."""
    re = rng.standard_normal(img.shape, dtype=F32)
    re *= F32(sigma)
    re += img
    im = rng.standard_normal(img.shape, dtype=F32)
    im *= F32(sigma)
    re *= re
    im *= im
    re += im
    return np.sqrt(re, out=re)


def acquire(
    img: Array, rng: np.random.Generator, texture: Array, bias: Array, texture_amp: float, sigma: float = 0.012
) -> Array:
    """Simulate the acquisition of a painted tissue map: tissue texture, bias field, Rician noise, clip.

    Args:
        img: ``D×H×W`` tissue intensities (modified in place).
        texture: unit-variance smooth noise, applied as ``1 + texture_amp · texture``.
        bias: multiplicative bias field (:func:`bias_field`).
        sigma: Rician noise level (air then reads ≈ 1.25 σ on average).

    Returns:
        float32 image in [0, 1].
    """
    img *= F32(1.0) + F32(texture_amp) * texture
    img *= bias
    return np.clip(rician(img, sigma, rng), 0.0, 1.0)


def subject_meta(seed: int, tissues: dict[str, float], params: dict) -> dict:
    """``Volume.meta`` of a phantom: seed, tissue table and the drawn parameters as plain Python values."""
    plain = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in params.items() if k != "rot"}
    return {"seed": seed, "tissues": dict(tissues), "params": plain}


def curve(ctrl: Sequence[Sequence[float]], n_per: int = 8) -> Array:
    """Catmull–Rom spline through control points ``(k, d)``; returns ``((k-1)·n_per + 1, d)`` samples."""
    p = np.asarray(ctrl, np.float64)
    p = np.concatenate([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]])
    t = np.linspace(0, 1, n_per, endpoint=False)[:, None]
    out = []
    for i in range(1, len(p) - 2):
        p0, p1, p2, p3 = p[i - 1], p[i], p[i + 1], p[i + 2]
        out.append(
            0.5 * (2 * p1 + (p2 - p0) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t**2 + (3 * p1 - p0 - 3 * p2 + p3) * t**3)
        )
    out.append(p[-2:-1])
    return np.concatenate(out)


def paint_tube(img: Array, frame: Frame, pts: Array, radii: Array | float, value: float, subject: bool = True) -> None:
    """Composite a tube (a chain of capsules) along the polyline ``pts`` with per-point ``radii``.

    Each segment is rasterised only inside its own bounding box, so thin vessels cost little.

    Args:
        img: ``D×H×W`` float32, modified in place.
        frame: the volume's frame.
        pts: ``(n, 3)`` polyline (subject frame if ``subject`` else array frame).
        radii: ``(n,)`` or scalar radius (same frame as ``pts``).
        value: tissue intensity.
    """
    pts = np.asarray(pts, np.float64)
    rad = np.broadcast_to(np.asarray(radii, np.float64), pts.shape[:1])
    if subject:
        pts = frame.to_array(pts)
        rad = rad * float(frame.scale.mean())
    h = frame.h
    for a, b, ra, rb in zip(pts[:-1], pts[1:], rad[:-1], rad[1:]):
        r = max(ra, rb) + h
        sl = frame.box_array(np.minimum(a, b) - r, np.maximum(a, b) + r)
        if sl is None:
            continue
        ab = b - a
        l2 = max(float(ab @ ab), 1e-12)
        d = [(ax[s] - F32(c)) for ax, s, c in zip(frame.axes, sl, a)]
        sz, sy, sx = (d[i] * F32(ab[i]) for i in range(3))
        s = sz[:, None, None] + sy[None, :, None] + sx[None, None, :]  # (p - a)·ab
        pa2 = (d[0] ** 2)[:, None, None] + (d[1] ** 2)[None, :, None] + (d[2] ** 2)[None, None, :]
        t = np.clip(s * F32(1.0 / l2), 0.0, 1.0)
        dist = np.sqrt(np.maximum(pa2 - t * (2 * s - t * F32(l2)), F32(0.0)))
        paint(img, soft(dist - (F32(ra) + t * F32(rb - ra)), h), value, sl)


def paint_ellipsoid(img: Array, frame: Frame, center, axes, value: float, rot: Array | None = None) -> None:
    """Composite a subject-frame ellipsoid (body axes = columns of ``rot``), evaluated in its bounding box."""
    sl = frame.box(center, max(float(np.max(a)) for a in axes))
    if sl is None:
        return
    q = frame.coords(sl)
    if rot is not None:
        q, center = rotated(q, center, rot), (0.0, 0.0, 0.0)
    paint(img, soft(ellipsoid_sd(q, center, axes), frame.h_subj), value, sl)
