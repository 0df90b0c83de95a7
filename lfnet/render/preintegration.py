"""Pre-integrated transfer functions: the colour and opacity of a whole ray segment from its two end values.

Plain sampling applies the TF to one value per step, so a sharp TF over a sharp boundary gives colours that
depend on where a sample happens to fall ("wood grain"). Pre-integration (Engel, Kraus & Ertl 2001) assumes
the scalar varies *linearly* between two consecutive samples and integrates the emission–absorption model
along that segment exactly; the result depends only on the front value ``s_f``, the back value ``s_b`` and the
segment length, and is looked up in a 2-D table.

Convention (``docs/conventions.md``):
    Segment (slab) ``k`` of a ray runs from ``t_k − Δs/2`` to ``t_k + Δs/2`` around its sample ``t_k`` (the
    slab the plain marcher charges to sample ``k``), so consecutive slabs share their end values. The TF's
    alpha is the opacity of a slab one *unit* thick, so its extinction per unit length is
    ``τ(s) = −ln(1 − α_tf(s))`` (capped at :data:`TAU_CAP` where ``α_tf = 1``) and its colour ``c(s)`` is
    not premultiplied. With ``s(u) = s_f + u·(s_b − s_f)``, ``u ∈ [0, 1]``, and ``ℓ = Δs / unit``:

        α = 1 − exp(−ℓ ∫₀¹ τ(s(u)) du)
        C = ℓ ∫₀¹ c(s(u)) τ(s(u)) exp(−ℓ ∫₀ᵘ τ(s(u')) du') du        (premultiplied colour)

    For ``s_f = s_b`` this is the plain marcher's opacity-corrected sample, ``α = 1 − (1 − α_tf)^ℓ``,
    ``C = c·α``; both marchers use the plain 1-D table when the end values differ by at most
    :data:`SAME_VALUE` (interpolating a constant volume can change its value in the last bit), so a constant
    volume renders identically with and without pre-integration.

    Shading is applied to the slab's mean colour ``C / α`` with the gradient where the slab absorbs its light:
    the centroid of its absorption under the same linear model (:func:`preintegration_centroid`), moved onto the
    data's own crossing for steep slabs (:mod:`lfnet.render.shading`). Depth heuristics: a crossing of an
    opacity level inside a slab is located by linear interpolation of the accumulated opacity between the slab's
    ends; ``peak``, ``gradient`` and ``expected`` put a slab at its sample.

What it does not fix: the scalar between two samples of trilinearly interpolated data is not linear (it
bends at every voxel face). For a smooth TF, point sampling is the midpoint rule and the linear segment is
the trapezoid rule *in the scalar*, whose error on curved data is about twice as large; pre-integration pays
off where the TF, not the data, varies faster than the step (``docs/benchmarks.md``).

Table build (vectorised, float64): the intensity axis is cut into the ``N − 1`` table cells, each cell into
``q`` sub-cells on which ``τ`` and ``c`` are taken at the sub-cell midpoint. All segments of one table diagonal
``j − i = k`` have the same length per unit intensity, ``ℓ / (k·h)``, so their sub-cells have the same
optical depths: per diagonal, the ``q`` sub-cells of every cell are composited front to back into one
(transmittance, colour) pair, and the windows of ``k`` consecutive cells are composited by binary doubling
(blocks of 1, 2, 4, … cells, ``O(N² log N)`` in all). This is the exact integral up to the sub-cell midpoint
rule, not the approximate length rescaling of Lum, Wilson & Ma's incremental build. Descending segments
(``s_b < s_f``) traverse the same cells in the reverse order.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from lfnet.transfer import TransferFunction, correct_opacity

__all__ = ["SAME_VALUE", "TAU_CAP", "preintegration_centroid", "preintegration_table", "square_has_opacity"]

#: Extinction per unit distance used where ``α_tf = 1`` (``e^−TAU_CAP`` ≈ 0 for any segment ≥ 0.02 unit).
TAU_CAP = 2000.0
#: End values closer than this make a constant slab (looked up in the 1-D table at its front value).
SAME_VALUE = 1e-6
_FINE = 4096  # sub-cells across [0, 1]: q = ceil(_FINE / (N − 1)) per table cell
_CHUNK = 128  # diagonals composited at once (bounds the working set)


def _composite(t1, c1, t2, c2):
    """Front ``(t1, c1)`` over back ``(t2, c2)``: transmittances multiply, colour adds behind the front."""
    return t1 * t2, c1 + t1[..., None] * c2


def _diagonals(tau: np.ndarray, col: np.ndarray, ks: np.ndarray, ell: float, n: int, q: int):
    """Transmittance ``[len(ks), n]`` and colour ``[len(ks), n, 3]`` of the segments from node ``i`` across ``k``
    cells for each ``k`` in ``ks`` (entries with ``i + k > n − 1`` are undefined), in the order the
    sub-cells ``tau``/``col`` are given."""
    nk = len(ks)
    cells = n - 1
    # transmittance from the cell's front to the back of each of its sub-cells, [nk, cells, q + 1]
    depth = np.cumsum(tau.reshape(cells, q), axis=1)
    trans = np.ones((nk, cells, q + 1))
    np.exp(-(ell / (ks * q))[:, None, None] * depth, out=trans[..., 1:])
    w = trans[..., :-1] - trans[..., 1:]  # [nk, cells, q] light each sub-cell absorbs (and emits)
    lvl_t = trans[..., -1].copy()  # [nk, cells] level 0: single cells
    lvl_c = np.einsum("kcs,csr->kcr", w, col.reshape(cells, q, 3))
    # pad to n entries so that reads past the end stay in range (they only feed undefined entries)
    lvl_t = np.concatenate([lvl_t, np.ones((nk, 1))], axis=1)
    lvl_c = np.concatenate([lvl_c, np.zeros((nk, 1, 3))], axis=1)
    acc_t = np.ones((nk, n))
    acc_c = np.zeros((nk, n, 3))
    pos = np.broadcast_to(np.arange(n), (nk, n)).copy()
    p = 0
    while (1 << p) <= ks[-1]:
        r0 = int(np.searchsorted(ks, 1 << p))  # rows with k < 2^p are complete (ks ascending)
        lvl_t, lvl_c = lvl_t[r0 - (nk - len(lvl_t)) :], lvl_c[r0 - (nk - len(lvl_c)) :]
        rows = np.arange(nk - r0)[:, None]
        bit = ((ks[r0:] >> p) & 1).astype(bool)
        if bit.any():
            at = np.minimum(pos[r0:], n - 1)
            nt, nc = _composite(acc_t[r0:], acc_c[r0:], lvl_t[rows, at], lvl_c[rows, at])
            acc_t[r0:] = np.where(bit[:, None], nt, acc_t[r0:])
            acc_c[r0:] = np.where(bit[:, None, None], nc, acc_c[r0:])
            pos[r0:] += bit[:, None] << p
        # next level: blocks of 2^(p+1) cells (reads past the end only feed undefined entries)
        shifted = np.minimum(np.arange(n) + (1 << p), n - 1)
        lvl_t, lvl_c = _composite(lvl_t, lvl_c, lvl_t[:, shifted], lvl_c[:, shifted])
        p += 1
    return acc_t, acc_c


def _fine_samples(tf, length: float, size: int):
    """The checked table size ``n``, the sub-cells per cell ``q``, and the TF's RGBA and optical depth per unit
    length at the sub-cell midpoints (the fine samples both tables integrate)."""
    if not (math.isfinite(length) and length > 0):
        raise ValueError(f"segment length must be a positive number of opacity units; got {length}")
    if size < 2:
        raise ValueError(f"preintegration_size must be >= 2; got {size}")
    n = int(size)
    q = max(1, -(-_FINE // (n - 1)))
    mids = (np.arange((n - 1) * q) + 0.5) / ((n - 1) * q)  # sub-cell midpoints
    rgba = tf(mids)
    with np.errstate(divide="ignore"):
        tau = np.minimum(-np.log1p(-np.minimum(rgba[:, 3], 1.0)), TAU_CAP)
    return n, q, rgba, tau


@functools.lru_cache(maxsize=32)
def preintegration_table(tf: TransferFunction, length: float, size: int = 256) -> np.ndarray:
    """The pre-integrated segment table of ``tf`` for segments ``length`` opacity units long.

    Args:
        tf: the transfer function (cached by identity; TFs are immutable).
        length: ``Δs / unit`` (segment length in units of the TF's opacity unit distance), > 0.
        size: ``N``, table nodes per axis; node ``i`` is intensity ``i / (N − 1)``.

    Returns:
        ``[N, N, 4]`` float32, ``[i_front, j_back] → (R, G, B, α)`` with *premultiplied* colour (the segment's
        integrated emission), alpha the segment's opacity. The diagonal is the plain opacity-corrected TF.

    >>> tf = TransferFunction.from_points([0, 1], [(1, 0, 0, 0.5), (1, 0, 0, 0.5)])
    >>> t = preintegration_table(tf, 2.0, 8)
    >>> bool(np.allclose(t[..., 3], 0.75) and np.allclose(t[..., 0], 0.75))
    True
    """
    n, q, rgba, tau = _fine_samples(tf, length, size)
    col = rgba[:, :3]
    table = np.zeros((n, n, 4))
    i = np.arange(n)
    for k0 in range(1, n, _CHUNK):
        ks = np.arange(k0, min(n, k0 + _CHUNK))
        for descending in (False, True):
            if descending:  # the same cells from high to low intensity: node N−1−i is the front
                t, c = _diagonals(tau[::-1], col[::-1], ks, length, n, q)
            else:
                t, c = _diagonals(tau, col, ks, length, n, q)
            for r, k in enumerate(ks):
                front = i[: n - k]
                back = front + k
                if descending:
                    front, back = n - 1 - front, n - 1 - back
                table[front, back, :3] = c[r, : n - k]
                table[front, back, 3] = 1.0 - t[r, : n - k]
    nodes = tf(np.linspace(0.0, 1.0, n))
    a = correct_opacity(nodes[:, 3], length, 1.0)
    table[i, i, :3] = nodes[:, :3] * a[:, None]
    table[i, i, 3] = a
    return table.astype(np.float32)


def _diagonal_moments(tau: np.ndarray, ks: np.ndarray, ell: float, n: int, q: int):
    """Transmittance and absorption moment ``[len(ks), n]`` of the segments from node ``i`` across ``k`` cells
    (as :func:`_diagonals`, without colour): the moment is ``∫ x dA(x)``, ``x`` the distance from the segment's
    front in cells and ``dA`` the light absorbed there (``∫ dA = α``)."""
    nk = len(ks)
    cells = n - 1
    depth = np.cumsum(tau.reshape(cells, q), axis=1)
    trans = np.ones((nk, cells, q + 1))
    np.exp(-(ell / (ks * q))[:, None, None] * depth, out=trans[..., 1:])
    w = trans[..., :-1] - trans[..., 1:]
    lvl_t = np.concatenate([trans[..., -1], np.ones((nk, 1))], axis=1)
    lvl_m = np.concatenate([w @ ((np.arange(q) + 0.5) / q), np.zeros((nk, 1))], axis=1)
    acc_t = np.ones((nk, n))
    acc_m = np.zeros((nk, n))
    pos = np.broadcast_to(np.arange(n), (nk, n)).copy()
    p = 0
    while (1 << p) <= ks[-1]:
        r0 = int(np.searchsorted(ks, 1 << p))
        lvl_t, lvl_m = lvl_t[r0 - (nk - len(lvl_t)) :], lvl_m[r0 - (nk - len(lvl_m)) :]
        rows = np.arange(nk - r0)[:, None]
        bit = ((ks[r0:] >> p) & 1).astype(bool)
        if bit.any():
            at = np.minimum(pos[r0:], n - 1)
            bt, bm = lvl_t[rows, at], lvl_m[rows, at]
            done = pos[r0:] - np.arange(n)  # cells composited so far: the block starts that far behind the front
            nm = acc_m[r0:] + acc_t[r0:] * (bm + done * (1.0 - bt))
            acc_m[r0:] = np.where(bit[:, None], nm, acc_m[r0:])
            acc_t[r0:] = np.where(bit[:, None], acc_t[r0:] * bt, acc_t[r0:])
            pos[r0:] += bit[:, None] << p
        shifted = np.minimum(np.arange(n) + (1 << p), n - 1)
        bt, bm = lvl_t[:, shifted], lvl_m[:, shifted]
        lvl_m = lvl_m + lvl_t * (bm + (1 << p) * (1.0 - bt))
        lvl_t = lvl_t * bt
        p += 1
    return acc_t, acc_m


def _constant_centroid(alpha: np.ndarray) -> np.ndarray:
    """Centroid of the light a constant slab of opacity ``α`` absorbs, a fraction of its length from its front:
    with optical depth ``x = −ln(1 − α)``, ``∫₀¹ u·x·e^{−xu} du / α = 1/x − (1 − α)/α`` (½ − x/12 for small x)."""
    a = np.clip(np.asarray(alpha, dtype=np.float64), 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.minimum(-np.log1p(-a), 1e300)
        exact = 1.0 / x - (1.0 - a) / a
    return np.where(x < 1e-4, 0.5 - x / 12.0, exact)


@functools.lru_cache(maxsize=32)
def preintegration_centroid(tf: TransferFunction, length: float, size: int = 256) -> np.ndarray:
    """Where inside a segment its light is absorbed: the shading point of a pre-integrated slab.

    Under the same model as :func:`preintegration_table` (the scalar linear from ``s_f`` to ``s_b``), the
    absorption-weighted mean position ``u* = ∫₀¹ u·dA(u) / α`` (``dA`` the light absorbed at ``u``), a fraction of
    the segment from its front. A slab that crosses a steep opacity edge absorbs, and so emits, its light at the
    crossing; shading it with the gradient there, instead of at its ends, puts the lighting on the surface.

    Args:
        tf, length, size: as :func:`preintegration_table`.

    Returns:
        ``[N, N]`` float32 in ``[0, 1]``, ``[i_front, j_back] → u*`` (½ where the segment is transparent).

    >>> tf = TransferFunction.from_points([0, 0.5, 0.5, 1], [(1, 1, 1, 0), (1, 1, 1, 0), (1, 1, 1, 1), (1, 1, 1, 1)])
    >>> c = preintegration_centroid(tf, 40.0, 5)  # from 0 to 1: opaque from the middle on
    >>> bool(abs(c[0, 4] - 0.5) < 0.01 and abs(c[4, 0] - 0.0) < 0.01 and c[0, 1] == 0.5)
    True
    """
    n, q, _, tau = _fine_samples(tf, length, size)
    cent = np.full((n, n), 0.5)
    i = np.arange(n)
    for k0 in range(1, n, _CHUNK):
        ks = np.arange(k0, min(n, k0 + _CHUNK))
        for descending in (False, True):
            t, m = _diagonal_moments(tau[::-1] if descending else tau, ks, length, n, q)
            for r, k in enumerate(ks):
                front = i[: n - k]
                back = front + k
                if descending:
                    front, back = n - 1 - front, n - 1 - back
                a = 1.0 - t[r, : n - k]
                with np.errstate(divide="ignore", invalid="ignore"):
                    cent[front, back] = np.where(a > 1e-12, m[r, : n - k] / (k * a), 0.5)
    nodes = tf(np.linspace(0.0, 1.0, n))
    cent[i, i] = _constant_centroid(correct_opacity(nodes[:, 3], length, 1.0))
    return np.clip(cent, 0.0, 1.0).astype(np.float32)


def square_has_opacity(alpha_table: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Whether a bilinear lookup with both end values in ``[lo, hi]`` can return non-zero opacity.

    A lookup at ``(s_f, s_b)`` reads nodes ``floor(s·(N−1))`` and the next along each axis, so it reads only
    the square of nodes ``a = floor(lo·(N−1)) … b = floor(hi·(N−1)) + 1``; the answer is whether that square
    holds a non-zero entry (exact for the table, so conservative for the marcher).

    Args:
        alpha_table: ``[N, N]`` segment opacities.
        lo, hi: arrays of equal shape with intensities in [0, 1].

    >>> t = np.zeros((5, 5)); t[3, 1] = 0.2
    >>> square_has_opacity(t, np.array([0.0, 0.0, 0.25]), np.array([0.1, 0.5, 0.55])).tolist()
    [False, True, True]
    """
    n = alpha_table.shape[0]
    ii, jj = np.nonzero(alpha_table > 0)
    # first[c] = smallest max(i, j) over non-zero entries with min(i, j) >= c (n when none)
    best = np.full(n + 1, n, dtype=np.int64)
    np.minimum.at(best, np.minimum(ii, jj), np.maximum(ii, jj))
    first = np.minimum.accumulate(best[::-1])[::-1]
    a = np.clip(np.floor(np.asarray(lo) * (n - 1)).astype(np.int64), 0, n - 1)
    b = np.clip(np.floor(np.asarray(hi) * (n - 1)).astype(np.int64) + 1, 0, n - 1)
    return first[a] <= b
