"""A procedural T1-weighted-like head phantom.

Tissue intensities (:data:`HEAD_TISSUES`, before bias field and noise):

==============  =====  ==========================================================
tissue          value  where
==============  =====  ==========================================================
air             0.00   background, sinuses ``sinus_air`` 0.02
skin            0.50   outer scalp / face layer
fat             0.92   subcutaneous fat, orbital fat
muscle          0.35   face and neck soft tissue
cortical_bone   0.05   inner and outer skull tables
marrow          0.75   diploë, palate, mandible; vertebral bodies ``vertebra`` 0.60, ``disc`` 0.30
csf             0.18   subarachnoid space, sulci, ventricles
grey_matter     0.42   folded cortical ribbon, cerebellar cortex
white_matter    0.62   cerebral and cerebellar white matter
deep_grey       0.52   thalamus, caudate, putamen
brainstem       0.56   midbrain, pons, medulla, spinal cord, optic nerves
vitreous        0.12   eye globes (``lens`` 0.50)
==============  =====  ==========================================================

Orientation: array axes ``(D, H, W)`` = world ``(z, y, x)``; the face looks to ``+z`` (large D index), the
vertex is at ``+y`` (large H index), ``+x`` is the subject's left. The natural box is a cube, so a cubic
``shape`` gives isotropic unit spacing and other shapes get the spacing that keeps the box cubic.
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
    rotation,
    sample,
    smax,
    smin,
    smooth_noise,
    soft,
    subject_meta,
)

__all__ = ["HEAD_TISSUES", "head"]

HEAD_TISSUES: dict[str, float] = {
    "air": 0.0,
    "sinus_air": 0.02,
    "skin": 0.5,
    "fat": 0.92,
    "muscle": 0.35,
    "cortical_bone": 0.05,
    "marrow": 0.75,
    "vertebra": 0.6,
    "disc": 0.3,
    "csf": 0.18,
    "grey_matter": 0.42,
    "white_matter": 0.62,
    "deep_grey": 0.52,
    "brainstem": 0.56,
    "vitreous": 0.12,
    "lens": 0.5,
}
T = HEAD_TISSUES
HEAD_ASPECT = (1.0, 1.0, 1.0)
_CAV_C = (-0.06, 0.22, 0.0)  # centre of the cranial cavity (subject frame)
_REF_AX = (0.52, 0.48, 0.4)  # reference ellipsoid on which the sulcal pattern is drawn


def _params(rng: np.random.Generator) -> dict:
    """All scalar per-subject parameters, drawn in a fixed order (independent of the shape)."""
    size = rng.uniform(0.9, 1.1)
    prop = rng.uniform([0.93, 0.94, 0.92], [1.07, 1.06, 1.08])  # length (z), height (y), width (x)
    rot, ang = random_rotation(rng, 4.0)
    return {
        "size": float(size),
        "scale": 0.93 * size * prop,
        "rot": rot,
        "angles_deg": ang,
        "shift": rng.uniform(-0.02, 0.02, 3) + np.array((0.0, -0.08, 0.0)),  # brain nearer the box centre
        "ventricles": float(rng.uniform(0.7, 1.5)),
        "gm": float(rng.uniform(0.034, 0.042)),
        "sulcus_depth": float(rng.uniform(0.07, 0.1)),
        "skull": rng.uniform(0.85, 1.2, 3),  # inner table, diploë, outer table thickness factors
        "scalp_fat": float(rng.uniform(0.025, 0.045)),
        "eye_x": float(rng.uniform(0.18, 0.22)),
        "nose": rng.uniform(0.85, 1.15, 2),  # length, height
        "bias": float(rng.uniform(0.1, 0.2)),
    }


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return F32(0.5) * (np.tanh(F32(0.5) * x) + F32(1.0))


def _cavity(q, p: dict) -> np.ndarray:
    """Signed distance of the cranial cavity: an egg cut by the stepped skull base (posterior → anterior)."""
    qz, qy, _ = q
    ell = ellipsoid_sd(q, _CAV_C, (0.6, (0.72, 0.55), 0.47))
    # skull-base height rises in two steps: posterior fossa -0.42, middle fossa -0.12, anterior fossa 0.13
    s1, s2 = _sigmoid((qz + 0.16) / 0.04), _sigmoid((qz - 0.24) / 0.04)
    yf = F32(-0.42) + F32(0.3) * s1 + F32(0.25) * s2
    slope = F32(0.3 / 0.04) * s1 * (1 - s1) + F32(0.25 / 0.04) * s2 * (1 - s2)
    floor = (yf - qy) / np.sqrt(1 + slope * slope)
    return smax(ell, floor, 0.05)


def _scalp_skull(img, fr: Frame, q, p: dict, n_low: np.ndarray) -> np.ndarray:
    """Paints skin, fat, muscle and the skull; returns the cavity distance."""
    qz, qy, qx = q
    h = fr.h_subj
    t_in, t_dip, t_out = 0.022 * p["skull"][0], 0.035 * p["skull"][1], 0.022 * p["skull"][2]
    t_skull, t_skin, t_fat = t_in + t_dip + t_out, 0.022, p["scalp_fat"]
    d_cav = _cavity(q, p)
    vault = d_cav - F32(t_skull + t_skin + t_fat)
    face = ellipsoid_sd(q, (0.2, -0.24, 0.0), (0.46, (0.5, 0.36), 0.42))
    neck = smax(ellipsoid_sd((qz, qx), (-0.1, 0.0), (0.36, 0.38)), qy + F32(0.3), 0.05)
    d_head = smin(smin(vault, face, 0.14), neck, 0.15)
    # the nose: a tilted ellipsoid blended onto the face
    nl, nh = p["nose"]
    c_nose = (0.63, -0.1, 0.0)
    sl = fr.box(c_nose, 0.2)
    if sl is not None:
        qn = rotated(fr.coords(sl), c_nose, rotation((-25.0, 0.0, 0.0)))
        nose = ellipsoid_sd(qn, (0.0, 0.0, 0.0), (0.11 * nl, 0.15 * nh, 0.06))
        d_head[sl] = smin(d_head[sl], nose, 0.05)
    paint(img, soft(d_head, h), T["skin"])
    paint(img, soft(d_head + F32(t_skin), h), T["fat"])
    paint(img, soft(d_head + F32(t_skin + t_fat), h), T["muscle"])
    paint(img, soft(d_cav - F32(t_skull), h), T["cortical_bone"])
    paint(img, soft(d_cav - F32(t_in) - F32(t_dip) * (1 + F32(0.4) * n_low), h), T["marrow"])
    paint(img, soft(d_cav - F32(t_in), h), T["cortical_bone"])
    paint(img, soft(d_cav, h), T["csf"])
    return d_cav


def _fold_grid(rng: np.random.Generator, lam: float):
    """Folding noise on a subject-frame grid around :data:`_REF_AX`, with its gradient along the surface.

    Returns:
        ``(field, tangential_gradient, lo, step)`` for :func:`sample`.
    """
    step = lam / 5.0
    half = np.asarray(_REF_AX) * 1.1 + 2 * step
    axes = [np.linspace(-e, e, int(np.ceil(2 * e / step)) + 1).astype(F32) for e in half]
    f, (gz, gy, gx) = smooth_noise(rng, (axes, half), lam, grad=True)
    z, y, x = (a / F32(r * r) for a, r in zip(axes, _REF_AX))  # ellipsoid normal direction per node
    nz, ny, nx = z[:, None, None], y[None, :, None], x[None, None, :]
    gn = (gz * nz + gy * ny + gx * nx) / np.sqrt(nz * nz + ny * ny + nx * nx + F32(1e-6))
    gt = np.sqrt(np.maximum(gz * gz + gy * gy + gx * gx - gn * gn, F32(1e-3)))
    gt = np.maximum(gt, F32(0.4) * gt.mean())  # caps the width of sulci where the pattern is flat
    return f, gt, -half, [float(a[1] - a[0]) for a in axes]


def _cortex(img, fr: Frame, q, p: dict, d_cav, fold, n_low) -> None:
    """Grey-matter ribbon with a folded inner boundary, CSF-filled sulci, white matter beneath.

    Sulci are the zero set of a noise field sampled on a reference ellipsoid and extended radially, so they
    cut into the cortex perpendicular to its surface; white matter fills each gyrus below the grey ribbon.
    """
    qz, qy, qx = q
    h = fr.h_subj
    t_csf, gm = 0.03, p["gm"]
    d_cer = smax(d_cav + F32(t_csf), F32(-0.07) - qy, 0.06)  # tentorium: the cerebrum ends above it
    # interhemispheric fissure: a midline CSF sheet everywhere outside the callosal / diencephalic ellipse
    fis = np.maximum(np.abs(qx) - F32(0.005), -ellipsoid_sd((qz, qy), (-0.02, 0.22), (0.34, 0.24)))
    d_cer = np.maximum(d_cer, -fis)
    depth = -d_cer
    # sulcal depth: seeded variation, shallower on the medial surface (which sees the sheets edge-on)
    d_s = F32(p["sulcus_depth"]) * (1 + F32(0.35) * n_low) * np.clip(np.abs(qx) * F32(8.0), 0.35, 1.0)
    # distance to the nearest sulcus, evaluated only in the cortical band (elsewhere: far away)
    idx = np.flatnonzero((depth > -t_csf) & (depth < d_s + F32(gm + 2 * h)))
    rel = [qz.ravel()[idx] - F32(_CAV_C[0]), qy.ravel()[idx] - F32(_CAV_C[1]), qx.ravel()[idx]]
    rho = np.sqrt(sum((r / F32(a)) ** 2 for r, a in zip(rel, _REF_AX)))
    rho = np.maximum(rho, F32(0.05))
    # mostly radial sheets; half of the radial position is kept so that deep sulci bend a little
    on_ref = [r * ((F32(0.5) + F32(0.5) * rho) / rho) for r in rel]
    f, gt, lo, step = fold
    dist = np.ones(img.shape, F32)
    dist.ravel()[idx] = np.abs(sample(f, lo, step, on_ref)) / sample(gt, lo, step, on_ref) * rho
    sd_wm = np.maximum(F32(gm) - depth, np.minimum(F32(gm) - dist, d_s + F32(gm) - depth))
    sd_sulcus = np.maximum(np.maximum(dist - F32(0.013), depth - d_s), -depth - F32(t_csf))
    paint(img, soft(d_cer, h), T["grey_matter"])
    paint(img, soft(sd_wm, h), T["white_matter"])
    paint(img, soft(sd_sulcus, h), T["csf"])


def _deep(img, fr: Frame, p: dict) -> None:
    """Deep grey nuclei, lateral ventricles (C-shaped, crescent cross-section) and the third ventricle."""
    for s in (-1.0, 1.0):
        paint_ellipsoid(img, fr, (-0.06, 0.22, 0.085 * s), (0.1, 0.065, 0.06), T["deep_grey"])  # thalamus
        paint_ellipsoid(img, fr, (0.17, 0.3, 0.1 * s), (0.07, 0.055, 0.04), T["deep_grey"])  # caudate head
        paint_ellipsoid(img, fr, (0.05, 0.22, 0.2 * s), (0.1, 0.07, 0.04), T["deep_grey"])  # putamen
    v = p["ventricles"]
    for s in (-1.0, 1.0):
        body = [(0.24, 0.3, 0.04), (0.12, 0.37, 0.042), (-0.06, 0.38, 0.055), (-0.22, 0.31, 0.11), (-0.36, 0.26, 0.1)]
        r = np.interp(np.linspace(0, 1, 33), [0, 0.15, 0.5, 0.75, 1.0], [0.028, 0.038, 0.03, 0.04, 0.012]) * v
        pts = curve([(z, y, x * s) for z, y, x in body], 8)
        paint_tube(img, fr, pts, np.minimum(r, 0.06), T["csf"])
        wing = pts + np.array([0.0, -0.018 * v, 0.035 * s])  # the lateral wing of the crescent
        paint_tube(img, fr, wing[3:-6], 0.55 * r[3:-6], T["csf"])
        temporal = curve([(-0.22, 0.31, 0.11 * s), (-0.2, 0.15, 0.2 * s), (-0.04, 0.04, 0.24 * s)], 8)
        paint_tube(img, fr, temporal, 0.016 * v, T["csf"])
    paint_ellipsoid(img, fr, (-0.04, 0.2, 0.0), (0.11, 0.07, 0.009 + 0.005 * v), T["csf"])


def _posterior_fossa(img, fr: Frame, p: dict, fold_f) -> None:
    """Cerebellum (folia, white-matter tree), fourth ventricle, brain stem, cord, vertebrae, airway."""
    c, ax = (-0.32, -0.22, 0.0), (0.22, (0.15, 0.13), 0.34)
    sl = fr.box(c, 0.34)
    if sl is not None:
        q = fr.coords(sl)
        tex = fold_f[sl]
        sd = ellipsoid_sd(q, c, ax)
        h = fr.h_subj
        paint(img, soft(sd, h), T["grey_matter"], sl)
        # folia: thin CSF clefts parallel to the surface; arbor vitae: a white core with radial branches
        phase = (-sd / F32(0.06) + F32(0.3) * tex) % F32(1.0)
        folia = np.maximum((F32(0.5) - np.abs(phase - F32(0.5))) * F32(0.06) - F32(0.006), sd + F32(0.005))
        paint(img, soft(np.maximum(folia, -sd - F32(0.1)), h), T["csf"], sl)
        theta = np.arctan2(q[1] - F32(c[1]), q[0] - F32(c[0])) * F32(7 / (2 * np.pi)) + F32(0.15) * tex
        spoke = (F32(0.5) - np.abs(theta % F32(1.0) - F32(0.5))) * F32(0.2) - F32(0.022)
        wm = np.minimum(sd + F32(0.075) + F32(0.015) * tex, np.maximum(spoke, sd + F32(0.022)))
        paint(img, soft(wm, h), T["white_matter"], sl)
    paint_ellipsoid(img, fr, (-0.17, -0.12, 0.0), (0.025, 0.05, 0.04), T["csf"])  # fourth ventricle
    paint_ellipsoid(img, fr, (-0.04, -0.03, 0.0), (0.08, 0.09, 0.1), T["brainstem"])  # pons
    curve_pts = curve([(-0.04, 0.16, 0.0), (-0.07, -0.02, 0.0), (-0.12, -0.24, 0.0), (-0.16, -0.5, 0.0)], 8)
    cord = np.concatenate([curve_pts, [(-0.17, -1.4, 0.0)]])
    canal = cord[cord[:, 1] < -0.28]
    paint_tube(img, fr, canal, 0.065, T["csf"])
    paint_tube(img, fr, cord, np.interp(cord[:, 1], [-0.3, -0.1, 0.16], [0.042, 0.07, 0.065]), T["brainstem"])
    z_vert = -0.02
    paint_tube(img, fr, [(z_vert, -0.36, 0.0), (z_vert, -1.4, 0.0)], 0.075, T["disc"])
    for k in range(8):
        paint_ellipsoid(img, fr, (z_vert, -0.45 - 0.13 * k, 0.0), (0.075, 0.05, 0.08), T["vertebra"])
    paint_tube(img, fr, [(0.14, -0.22, 0.0), (0.13, -0.6, 0.0), (0.1, -1.4, 0.0)], 0.045, T["sinus_air"])


def _face(img, fr: Frame, p: dict) -> None:
    """Orbits (fat, globe with vitreous and lens, optic nerve), nasal cavity and maxillary sinuses."""
    ex = p["eye_x"]
    for s in (-1.0, 1.0):
        paint_ellipsoid(img, fr, (0.4, 0.04, ex * s), (0.15, 0.09, 0.095), T["fat"])
        paint_tube(
            img, fr, [(0.45, 0.04, ex * s), (0.3, 0.06, 0.8 * ex * s), (0.15, 0.08, 0.06 * s)], 0.02, T["brainstem"]
        )
        paint_ellipsoid(img, fr, (0.52, 0.04, ex * s), (0.08, 0.08, 0.08), T["vitreous"])
        paint_ellipsoid(img, fr, (0.59, 0.04, ex * s), (0.018, 0.04, 0.04), T["lens"])
        paint_ellipsoid(img, fr, (0.38, -0.15, 0.16 * s), (0.1, 0.09, 0.08), T["sinus_air"])
    paint_ellipsoid(img, fr, (0.44, -0.1, 0.0), (0.15, 0.1, 0.05), T["sinus_air"])
    # mouth: hard palate, oral slit, mandible (cortical shell around marrow) from one ramus to the other
    paint_ellipsoid(img, fr, (0.36, -0.25, 0.0), (0.17, 0.018, 0.12), T["marrow"])
    paint_ellipsoid(img, fr, (0.38, -0.4, 0.0), (0.16, 0.012, 0.11), T["sinus_air"])
    jaw = curve(
        [
            (0.08, -0.2, -0.27),
            (0.06, -0.48, -0.26),
            (0.28, -0.56, -0.2),
            (0.44, -0.58, 0.0),
            (0.28, -0.56, 0.2),
            (0.06, -0.48, 0.26),
            (0.08, -0.2, 0.27),
        ],
        8,
    )
    paint_tube(img, fr, jaw, 0.035, T["cortical_bone"])
    paint_tube(img, fr, jaw, 0.018, T["marrow"])


def head(seed: int = 0, shape: tuple[int, int, int] = (128, 128, 128)) -> Volume:
    """Generate a T1-weighted-like head volume.

    Args:
        seed: fully determines the subject (size, proportions, pose, folding, ventricles, bias, noise).
        shape: ``(D, H, W)``, each at least 8.

    Returns:
        :class:`~lfnet.volume.Volume` named ``head_{seed}`` with ``D×H×W`` float32 data in [0, 1]; the
        spacing keeps the physical box cubic; ``meta`` holds the seed, the tissue table and the parameters.

    Raises:
        ValueError: for a bad ``shape``.
    """
    shape = check_shape(shape)
    rng = np.random.default_rng(seed)
    p = _params(rng)
    half, spacing = box_geometry(shape, HEAD_ASPECT)
    fr = Frame(shape, half, p["rot"], p["scale"], p["shift"])
    n_low = smooth_noise(rng, fr, 0.35)
    fold = _fold_grid(rng, 0.045)
    texture = smooth_noise(rng, fr, 0.1)
    bias = bias_field(rng, fr, p["bias"])
    q = fr.coords()
    img = np.zeros(shape, F32)
    d_cav = _scalp_skull(img, fr, q, p, n_low)
    _cortex(img, fr, q, p, d_cav, fold, n_low)
    _deep(img, fr, p)
    _posterior_fossa(img, fr, p, texture)
    _face(img, fr, p)
    img = acquire(img, rng, texture, bias, texture_amp=0.025)
    return Volume(img, spacing=spacing, name=f"head_{seed}", meta=subject_meta(seed, HEAD_TISSUES, p))
