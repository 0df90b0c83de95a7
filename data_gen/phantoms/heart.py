"""A procedural contrast-enhanced cardiac MR angiography (MRA) phantom.

Tissue intensities (:data:`HEART_TISSUES`, before bias field and noise):

===============  =====  =========================================================
tissue           value  where
===============  =====  =========================================================
air              0.00   background outside the torso
lung             0.05   both lungs
csf              0.15   spinal canal (``disc`` 0.20, ``vertebra`` 0.35)
muscle           0.27   chest-wall and back muscles
soft_tissue      0.30   mediastinum, epicardial fat and other soft tissue
fat              0.33   subcutaneous fat
liver            0.40   liver below the right hemidiaphragm
myocardium       0.45   ventricular and atrial walls (left ventricle thickest)
vein             0.60   superior and inferior vena cava (arterial phase: less enhanced)
blood_pool       0.85   four chambers
pulmonary_vein   0.88   pulmonary veins into the left atrium
pulmonary        0.92   pulmonary trunk, left/right pulmonary arteries and their lung branches
aorta            0.95   aortic root, arch, its three branches, descending aorta
coronary         0.97   branching coronary arteries on the heart surface
===============  =====  =========================================================

Orientation: array axes ``(D, H, W)`` = world ``(z, y, x)``: anterior ``+z``, superior ``+y``, the subject's left
``+x`` (the apex points anterior, inferior and left). The natural box is 0.748 : 1 : 1 (the default shape
``(96, 128, 128)`` at isotropic unit spacing, like a chest field of view); other shapes get the spacing that
keeps this physical aspect.
"""

from __future__ import annotations

import numpy as np

from lfnet.volume import Volume

from ._fields import (
    F32,
    Frame,
    acquire,
    bias_field,
    box_geometry,
    check_shape,
    curve,
    ellipsoid_sd,
    paint,
    paint_ellipsoid,
    paint_tube,
    random_rotation,
    rotated,
    smax,
    smooth_noise,
    soft,
    subject_meta,
)

__all__ = ["HEART_TISSUES", "heart"]

HEART_TISSUES: dict[str, float] = {
    "air": 0.0,
    "lung": 0.05,
    "csf": 0.15,
    "disc": 0.2,
    "muscle": 0.27,
    "soft_tissue": 0.3,
    "fat": 0.33,
    "vertebra": 0.35,
    "liver": 0.4,
    "myocardium": 0.45,
    "vein": 0.6,
    "blood_pool": 0.85,
    "pulmonary_vein": 0.88,
    "pulmonary": 0.92,
    "aorta": 0.95,
    "coronary": 0.97,
}
T = HEART_TISSUES
HEART_ASPECT = (95.0, 127.0, 127.0)  # (96, 128, 128) voxels at unit spacing
_HEART_SCALE = 1.4  # heart-frame unit → subject units


def _params(rng: np.random.Generator) -> dict:
    """All scalar per-subject parameters, drawn in a fixed order (independent of the shape)."""
    size = rng.uniform(0.9, 1.1)
    prop = rng.uniform([0.92, 0.94, 0.93], [1.08, 1.06, 1.07])  # depth (z), height (y), width (x)
    rot, ang = random_rotation(rng, 4.0)
    axis = np.array([0.45, -0.5, 0.74]) + rng.uniform(-0.12, 0.12, 3)  # base → apex
    return {
        "size": float(size),
        "scale": 0.95 * size * prop,
        "rot": rot,
        "angles_deg": ang,
        "shift": rng.uniform(-0.02, 0.02, 3),
        "heart_center": np.array([0.08, -0.12, 0.14]) + rng.uniform(-0.03, 0.03, 3),
        "heart_axis": axis / np.linalg.norm(axis),
        "lv": float(rng.uniform(0.88, 1.12)),  # chamber size factors
        "rv": float(rng.uniform(0.85, 1.15)),
        "atria": float(rng.uniform(0.85, 1.15)),
        "lv_wall": float(rng.uniform(0.045, 0.06)),
        "arch": rng.uniform(-0.04, 0.04, 3),  # arch height, depth and width offsets
        "lungs": rng.uniform(0.93, 1.07, 2),  # width, height
        "bias": float(rng.uniform(0.1, 0.2)),
    }


def _heart_frame(p: dict) -> np.ndarray:
    """Rotation whose columns are the heart's long axis, the direction to the RV and their cross product."""
    el = p["heart_axis"]
    ea = np.array([1.0, 0.0, -0.5])  # the right ventricle sits anterior and to the right
    ea = ea - (ea @ el) * el
    ea /= np.linalg.norm(ea)
    return np.stack([el, ea, np.cross(el, ea)], axis=1)


def _chambers(p: dict) -> list[tuple[str, tuple, tuple, float]]:
    """(name, centre, blood-pool semi-axes, wall thickness) in heart-frame coordinates ``(l, a, b)``."""
    lv, rv, w = p["lv"], p["rv"], p["lv_wall"]
    return [
        ("rv", (-0.02, 0.12, 0.0), ((0.2 * rv, 0.17 * rv), 0.085 * rv, 0.16 * rv), 0.025),
        ("lv", (0.0, -0.03, 0.0), ((0.18 * lv, 0.21 * lv), 0.115 * lv, 0.12 * lv), w),
    ]


def _heart_sd(pts: np.ndarray, p: dict) -> np.ndarray:
    """Epicardial signed distance of the ventricles at heart-frame points ``(n, 3)`` (for the coronaries)."""
    d = None
    for _, c, ax, wall in _chambers(p):
        ax_out = tuple((a[0] + wall, a[1] + wall) if np.ndim(a) else a + wall for a in ax)
        e = ellipsoid_sd([pts[:, i] for i in range(3)], c, ax_out)
        d = e if d is None else np.minimum(d, e)
    return d


def _on_surface(x: np.ndarray, p: dict, offset: float) -> tuple[np.ndarray, np.ndarray]:
    """Project heart-frame points onto the epicardium pushed out by ``offset``; returns points, normals."""
    eps = 1e-3
    for _ in range(3):
        d = _heart_sd(x, p)
        g = np.stack([(_heart_sd(x + eps * e, p) - d) / eps for e in np.eye(3)], axis=1)
        n = g / np.linalg.norm(g, axis=1, keepdims=True)
        x = x - (d - offset)[:, None] * n
    return x, n


def _vessel_walk(rng, p, start, direction, length, step, target=None, pull=0.0, turn=0.25):
    """A random walk over the heart surface from ``start``: returns the heart-frame path ``(n, 3)``."""
    x, _ = _on_surface(np.asarray(start, np.float64)[None], p, 0.0)
    x, d = x[0], np.asarray(direction, np.float64)
    path = [x]
    for _ in range(max(int(length / step), 1)):
        if target is not None:
            d = d + pull * (np.asarray(target) - x) / (np.linalg.norm(np.asarray(target) - x) + 1e-9)
        d = d + turn * rng.standard_normal(3)
        x_new, n = _on_surface((x + step * d / np.linalg.norm(d))[None], p, 0.0)
        d = x_new[0] - x
        d -= (d @ n[0]) * n[0]
        x = x_new[0]
        path.append(x)
    return np.array(path)


def _coronaries(rng, p: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """Branching coronary trees: LAD with diagonals, LCx with marginals, RCA with marginals and the PDA.

    Returns:
        ``(path, radii)`` pairs in heart-frame coordinates.
    """
    apex = np.array([0.28, 0.0, 0.0])
    lad = _vessel_walk(rng, p, (-0.17, 0.05, 0.2), (1.0, 0.0, 0.0), 0.5, 0.03, apex, 0.5, 0.15)
    lcx = _vessel_walk(rng, p, (-0.17, 0.0, 0.2), (0.0, -0.7, -0.3), 0.42, 0.03, (-0.12, -0.1, -0.2), 0.4)
    rca = _vessel_walk(rng, p, (-0.17, 0.15, 0.15), (0.0, 0.6, -0.5), 0.55, 0.03, (-0.12, 0.1, -0.22), 0.4)
    trees = []
    pda = _vessel_walk(rng, p, rca[-1], (0.6, 0.0, -0.3), 0.35, 0.03, apex, 0.4, 0.2)  # posterior descending
    for trunk, r0 in ((lad, 0.02), (lcx, 0.018), (rca, 0.019), (pda, 0.012)):
        trees.append((trunk, np.linspace(r0, 0.45 * r0, len(trunk))))
        n_side = int(rng.integers(3, 6))
        for k in np.sort(rng.choice(np.arange(2, max(len(trunk) - 3, 3)), n_side, replace=False)):
            tangent = trunk[k + 1] - trunk[k]
            side = np.cross(tangent, trunk[k])  # sideways on the surface, either way
            side *= rng.choice([-1.0, 1.0]) / (np.linalg.norm(side) + 1e-9)
            dir0 = tangent / np.linalg.norm(tangent) + rng.uniform(0.7, 1.6) * side
            br = _vessel_walk(rng, p, trunk[k], dir0, rng.uniform(0.2, 0.4), 0.03, apex, 0.3, 0.3)
            rb = 0.6 * r0 * (1 - k / len(trunk) * 0.4)
            trees.append((br, np.linspace(rb, 0.5 * rb, len(br))))
            if rng.random() < 0.5 and len(br) > 4:  # a second-order twig
                j = int(rng.integers(1, len(br) - 2))
                tw = _vessel_walk(rng, p, br[j], br[j + 1] - br[j] + 0.8 * side, 0.12, 0.03, None, 0.0, 0.4)
                trees.append((tw, np.linspace(0.6 * rb, 0.35 * rb, len(tw))))
    return trees


def _lung_tree(rng, start, direction, length, radius, depth, out) -> None:
    """Recursive random pulmonary-artery tree in subject coordinates, appended to ``out``."""
    d = np.asarray(direction, np.float64)
    d /= np.linalg.norm(d)
    ctrl = [np.asarray(start, np.float64)]
    for _ in range(3):
        d = d + 0.35 * rng.standard_normal(3)
        d /= np.linalg.norm(d)
        ctrl.append(ctrl[-1] + d * length / 3)
    pts = curve(ctrl, 4)
    out.append((pts, np.linspace(radius, 0.75 * radius, len(pts))))
    if depth > 0:
        for _ in range(2):
            _lung_tree(rng, pts[-1], d + 0.8 * rng.standard_normal(3), 0.75 * length, 0.7 * radius, depth - 1, out)


def _chest(img: np.ndarray, fr: Frame, p: dict) -> None:
    """Torso wall, lungs, liver and spine (full-volume fields)."""
    h = fr.h_subj
    qz, qy, qx = fr.coords()
    # torso wall: subcutaneous fat, muscle, inner soft tissue; the back is flatter than the chest
    torso = ellipsoid_sd((qz, qx), (0.0, 0.0), ((0.56, 0.62), 0.93))
    for depth, tissue in ((0.0, "fat"), (0.05, "muscle"), (0.11, "soft_tissue")):
        paint(img, soft(torso + F32(depth), h), T[tissue])

    # lungs fill the thoracic cavity above the diaphragm domes (right higher), outside the mediastinum
    # and the paravertebral gutters; the liver lies under the right dome
    def bump(x: np.ndarray, c: float) -> np.ndarray:
        return np.exp((x - F32(c)) ** 2 * F32(-1.0 / 0.08))

    lw, lh = p["lungs"]
    dome = F32(-0.6 * lh) + F32(0.26) * bump(qx, -0.38) + F32(0.2) * bump(qx, 0.4) + F32(0.12) * qz
    cavity = torso + F32(0.12)
    mediastinum = ellipsoid_sd((qz, qx), (0.1, 0.02), (0.6, 0.13 / lw))
    spine = ellipsoid_sd((qz, qx), (-0.48, 0.0), (0.2, 0.17))
    lungs = smax(smax(cavity, dome - qy, 0.08), -np.minimum(mediastinum, spine), 0.06)
    apex = qy - F32(0.85 * lh) + F32(1.5) * (np.abs(qx) - F32(0.45)) ** 2  # rounded lung apices
    lungs = smax(lungs, apex, 0.1)
    paint(img, soft(lungs, h), T["lung"])
    liver = np.maximum(smax(cavity, qy - dome + F32(0.03), 0.05), qx - F32(0.15))
    paint(img, soft(liver, h), T["liver"])
    # spine: vertebral bodies and discs, the canal behind them
    paint_tube(img, fr, [(-0.45, 1.2, 0.0), (-0.45, -1.2, 0.0)], 0.085, T["disc"])
    for k in range(-6, 7):
        paint_ellipsoid(img, fr, (-0.45, 0.16 * k, 0.0), (0.085, 0.065, 0.095), T["vertebra"])
    paint_tube(img, fr, [(-0.58, 1.2, 0.0), (-0.58, -1.2, 0.0)], 0.04, T["csf"])


def _cardiac(img: np.ndarray, fr: Frame, p: dict):
    """Epicardial fat, atria and ventricles; returns the heart-frame → subject map and the atrial centres."""
    h = fr.h_subj
    # heart: atria, then ventricles (the LV wall overpaints the RV side: the septum), all in a local box
    rh = _heart_frame(p)
    hc, hs = p["heart_center"], _HEART_SCALE
    sl = fr.box(hc, 0.6)
    qh = tuple(c * F32(1.0 / hs) for c in rotated(fr.coords(sl), hc, rh))  # heart-frame coordinates
    hh = h / hs
    paint(img, soft(ellipsoid_sd(qh, (-0.05, 0.05, 0.0), (0.36, 0.26, 0.25)), hh), T["soft_tissue"], sl)
    a = p["atria"]
    atria = [np.array(c) for c in ((-0.31, -0.12, 0.03), (-0.25, 0.12, -0.1))]  # LA, RA (heart frame)
    for c, ax in zip(atria, ((0.09 * a, 0.1 * a, 0.13 * a), (0.11 * a, 0.1 * a, 0.11 * a))):
        paint(img, soft(ellipsoid_sd(qh, c, tuple(x + 0.02 for x in ax)), hh), T["myocardium"], sl)
        paint(img, soft(ellipsoid_sd(qh, c, ax), hh), T["blood_pool"], sl)
    for _, c, ax, wall in _chambers(p):
        ax_out = tuple((v[0] + wall, v[1] + 0.7 * wall) if np.ndim(v) else v + wall for v in ax)
        paint(img, soft(ellipsoid_sd(qh, c, ax_out), hh), T["myocardium"], sl)
        paint(img, soft(ellipsoid_sd(qh, c, ax), hh), T["blood_pool"], sl)

    def to_subject(pts):
        return hc + hs * np.asarray(pts) @ rh.T

    return to_subject, atria


def _great_vessels(img: np.ndarray, fr: Frame, p: dict, rng: np.random.Generator, to_subject, atria) -> None:
    """Aorta with its arch branches, pulmonary arteries with random lung trees, pulmonary veins, venae cavae."""
    dz, dy, dx = p["arch"]
    aorta = curve(
        [
            to_subject((-0.12, -0.03, 0.0)),
            to_subject((-0.27, 0.02, 0.06)),
            (0.06, 0.15, -0.06),
            (0.05 + dz, 0.3 + dy, -0.08),
            (-0.06 + dz, 0.42 + dy, 0.0 + dx),
            (-0.2, 0.38 + dy, 0.08 + dx),
            (-0.3, 0.22, 0.1),
            (-0.32, 0.0, 0.1),
            (-0.33, -0.5, 0.08),
            (-0.32, -1.3, 0.05),
        ],
        8,
    )
    paint_tube(
        img, fr, aorta, np.interp(np.arange(len(aorta)), [0, 24, 48, 72], [0.07, 0.075, 0.062, 0.055]), T["aorta"]
    )
    top = aorta[32]
    branches = [
        [
            top + np.array((0.06, -0.02, -0.06)),
            (0.06, 0.56 + dy, -0.13),
            (0.02, 0.64, -0.26),
            (-0.04, 0.7, -0.5),
            (-0.05, 0.72, -0.9),
        ],
        [(0.06, 0.56 + dy, -0.13), (0.07, 0.75, -0.13), (0.07, 1.2, -0.14)],
        [top + np.array((0.0, 0.0, 0.02)), (-0.02, 0.62 + dy, 0.05), (0.0, 1.2, 0.09)],
        [top + np.array((-0.08, -0.01, 0.06)), (-0.12, 0.58 + dy, 0.2), (-0.1, 0.66, 0.45), (-0.08, 0.7, 0.9)],
    ]
    for br, r in zip(branches, (0.038, 0.028, 0.03, 0.032)):
        paint_tube(img, fr, curve(br, 8), r, T["aorta"])
    trunk = curve(
        [to_subject((-0.1, 0.12, 0.1)), to_subject((-0.2, 0.08, 0.2)), (0.1, 0.24, 0.06), (0.0, 0.26, 0.06)], 8
    )
    paint_tube(img, fr, trunk, 0.065, T["pulmonary"])
    trees: list = []
    for s, ctrl in (
        (1.0, [(0.0, 0.26, 0.06), (-0.04, 0.26, 0.22), (-0.06, 0.22, 0.36)]),
        (-1.0, [(0.0, 0.26, 0.06), (-0.04, 0.2, -0.12), (-0.06, 0.18, -0.34)]),
    ):
        paint_tube(img, fr, curve(ctrl, 8), 0.05, T["pulmonary"])
        for d in ((0.1, 0.7, 0.4 * s), (0.2, -0.7, 0.5 * s), (-0.4, -0.5, 0.5 * s), (0.0, 0.0, 1.0 * s)):
            _lung_tree(rng, ctrl[-1], d, 0.2, 0.035, 3, trees)
    for pts, r in trees:
        paint_tube(img, fr, pts, r, T["pulmonary"])
    for c in atria[:1]:
        la = to_subject(c)
        for s in (-1.0, 1.0):
            for dy_v in (0.06, -0.06):
                paint_tube(
                    img,
                    fr,
                    [la, la + np.array((-0.06, dy_v, 0.16 * s + 0.1)), la + np.array((-0.08, dy_v, 0.34 * s + 0.1))],
                    0.028,
                    T["pulmonary_vein"],
                )
    ra = to_subject(atria[1])
    paint_tube(
        img, fr, curve([(0.0, 0.75, -0.16), (-0.01, 0.3, -0.15), ra + np.array((0.0, 0.05, 0.0))], 6), 0.045, T["vein"]
    )
    paint_tube(img, fr, curve([ra, (-0.05, -0.6, -0.1), (-0.07, -1.3, -0.08)], 6), 0.05, T["vein"])


def _coronary_arteries(img: np.ndarray, fr: Frame, p: dict, rng: np.random.Generator, to_subject) -> None:
    """Left main and right ostia from the aortic root, then the random branching trees on the epicardium."""
    root = to_subject((-0.27, 0.02, 0.06))
    for end in ((-0.17, 0.02, 0.2), (-0.17, 0.15, 0.15)):  # left main and proximal right coronary
        paint_tube(img, fr, [root, to_subject(_on_surface(np.array([end]), p, 0.02)[0][0])], 0.024, T["coronary"])
    for path, radii in _coronaries(rng, p):
        out, _ = _on_surface(path, p, 0.0)
        out = out + _on_surface(out, p, 0.0)[1] * radii[:, None] * 1.1  # lie on, not in, the muscle
        paint_tube(img, fr, to_subject(out), radii, T["coronary"])


def heart(seed: int = 0, shape: tuple[int, int, int] = (96, 128, 128)) -> Volume:
    """Generate a contrast-enhanced cardiac MRA-like chest volume.

    Args:
        seed: fully determines the subject (size, proportions, pose, heart axis, chamber sizes, arch,
            coronary and pulmonary branching, bias field, noise).
        shape: ``(D, H, W)``, each at least 8.

    Returns:
        :class:`~lfnet.volume.Volume` named ``heart_{seed}``, ``D×H×W`` float32 data in [0, 1]; the spacing
        keeps the physical box at 0.748 : 1 : 1; ``meta`` holds the seed, the tissue table and parameters.

    Raises:
        ValueError: for a bad ``shape``.
    """
    shape = check_shape(shape)
    rng = np.random.default_rng(seed)
    p = _params(rng)
    half, spacing = box_geometry(shape, HEART_ASPECT)
    fr = Frame(shape, half, p["rot"], p["scale"], p["shift"])
    texture = smooth_noise(rng, fr, 0.1)
    bias = bias_field(rng, fr, p["bias"])
    img = np.zeros(shape, F32)
    _chest(img, fr, p)
    to_subject, atria = _cardiac(img, fr, p)
    _great_vessels(img, fr, p, rng, to_subject, atria)
    _coronary_arteries(img, fr, p, rng, to_subject)
    img = acquire(img, rng, texture, bias, texture_amp=0.03)
    return Volume(img, spacing=spacing, name=f"heart_{seed}", meta=subject_meta(seed, HEART_TISSUES, p))
