"""Tests of the procedural phantoms in :mod:`data_gen.phantoms` (small shapes, well under a second each)."""

from __future__ import annotations

import importlib
import itertools

import numpy as np
import pytest

from data_gen.phantoms import HEAD_TISSUES, HEART_TISSUES, PHANTOMS, head, heart
from data_gen.phantoms._fields import Frame, rotation
from lfnet.volume import Volume

SMALL = {"head": (48, 48, 48), "heart": (36, 48, 48)}


def _mask_stats(data: np.ndarray, thr: float = 0.1) -> tuple[float, tuple[int, int, int]]:
    """Fraction of voxels above ``thr`` and the bounding-box size (voxels) along ``(D, H, W)``."""
    idx = np.nonzero(data > thr)
    return float((data > thr).mean()), tuple(int(i.max() - i.min() + 1) for i in idx)  # type: ignore[return-value]


def test_registry():
    assert PHANTOMS == {"heart": heart, "head": head}


@pytest.mark.parametrize("kind", ["head", "heart"])
def test_deterministic(kind):
    a = PHANTOMS[kind](3, SMALL[kind])
    b = PHANTOMS[kind](3, SMALL[kind])
    assert isinstance(a, Volume)
    assert a.name == f"{kind}_3"
    assert a.numpy().tobytes() == b.numpy().tobytes()


@pytest.mark.parametrize("kind", ["head", "heart"])
def test_range_dtype_and_finite(kind):
    data = PHANTOMS[kind](1, SMALL[kind]).numpy()
    assert data.dtype == np.float32
    assert np.isfinite(data).all()
    assert data.min() >= 0.0 and data.max() <= 1.0
    assert data.max() > 0.8  # bright tissue (fat / contrast blood) is present
    assert np.median(data[:, :, :2]) < 0.06  # the outermost columns are air (or dark)


def test_head_seeds_differ():
    vols = [head(s, SMALL["head"]).numpy() for s in range(4)]
    for a, b in itertools.pairwise(vols):
        assert np.abs(a - b).mean() > 0.03
    stats = [_mask_stats(v) for v in vols]
    fractions = np.array([f for f, _ in stats])
    assert fractions.std() / fractions.mean() > 0.04  # head volume varies by several per cent
    assert len({bbox for _, bbox in stats}) > 1  # and so does its bounding box


def test_heart_seeds_differ():
    vols = [heart(s, SMALL["heart"]).numpy() for s in range(3)]
    for a, b in itertools.pairwise(vols):
        assert np.abs(a - b).mean() > 0.02
    bright = [(v > 0.7) for v in vols]  # blood pools and contrast-filled vessels
    for a, b in itertools.pairwise(bright):
        assert (a != b).mean() > 0.005  # vessel paths / chambers moved, not just noise


@pytest.mark.parametrize(("kind", "shape"), [("head", (40, 56, 32)), ("heart", (24, 40, 36)), ("head", (8, 8, 8))])
def test_shape_and_spacing(kind, shape):
    vol = PHANTOMS[kind](0, shape)
    assert vol.shape == shape
    ext = np.array(vol.extent)
    natural = np.array([1.0, 1.0, 1.0]) if kind == "head" else np.array([95 / 127, 1.0, 1.0])
    np.testing.assert_allclose(ext, natural, atol=1e-5)  # the physical box keeps the natural aspect


def test_default_spacing_isotropic():
    assert head(0, (32, 32, 32)).spacing == (1.0, 1.0, 1.0)
    assert heart(0).spacing == (1.0, 1.0, 1.0)  # the default (96, 128, 128) has the natural aspect
    np.testing.assert_allclose(heart(0, (24, 32, 32)).spacing, 1.0, rtol=0.01)  # nearly so
    sz, sy, sx = heart(0, (32, 32, 32)).spacing
    assert sz == 1.0 and sy == sx and sy > 1.3


@pytest.mark.parametrize("bad", [(7, 48, 48), (48, 48), (48, 48, 48, 1), (48.0, 48, 48), "abc", None, (True, 9, 9)])
@pytest.mark.parametrize("kind", ["head", "heart"])
def test_bad_shape_raises(kind, bad):
    with pytest.raises(ValueError, match=r"shape must be three integers"):
        PHANTOMS[kind](0, bad)


def test_resolution_independent_subject():
    """One seed is one subject: its head occupies the same fraction of the box at any resolution."""
    f32, bb32 = _mask_stats(head(5, (32, 32, 32)).numpy())
    f64, bb64 = _mask_stats(head(5, (64, 64, 64)).numpy())
    assert abs(f32 - f64) < 0.01
    np.testing.assert_allclose(np.array(bb32) / 32, np.array(bb64) / 64, atol=0.05)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_head_tissues_where_expected(seed):
    vol = head(seed, (64, 64, 64))
    data = vol.numpy()
    # the volume centre lies in the deep brain: white matter / brain stem (or ventricle CSF)
    centre = data[31:33, 31:33, 31:33]
    wm, csf = HEAD_TISSUES["white_matter"], HEAD_TISSUES["csf"]
    assert 0.7 * wm < np.median(centre) < 1.25 * wm or np.median(centre) < 1.6 * csf
    # the dark vitreous of both eyes, where the subject's parameters put them
    prm = vol.meta["params"]
    fr = Frame(vol.shape, (1.0, 1.0, 1.0), rotation(prm["angles_deg"]), prm["scale"], prm["shift"])
    for x in (-prm["eye_x"], prm["eye_x"]):
        p = fr.to_array(np.array([0.52, 0.04, x]))
        i = np.round((p + 1.0) / 2.0 * 63).astype(int)
        eye = data[i[0] - 1 : i[0] + 2, i[1] - 1 : i[1] + 2, i[2] - 1 : i[2] + 2]
        assert np.median(eye) < 0.3, (x, np.median(eye))


@pytest.mark.parametrize("seed", [0, 4])
def test_head_orientation(seed):
    data = head(seed, (64, 64, 64)).numpy()
    mask = data > 0.1
    z, y, x = np.nonzero(mask)
    # vertex up: the neck leaves through the bottom face, the top of the skull stays inside the box
    assert mask[:, 0, :].any() and not mask[:, -1, :].any()
    assert y.max() > 0.8 * 63
    # face forward: the most anterior point is the nose tip, on the midline and below the brain
    k = np.argmax(z)
    assert z[k] > 0.75 * 63
    assert abs(x[k] - 31.5) <= 3 and y[k] < 31.5
    # ... while the back of the head is the rounded occiput, higher up
    assert y[np.argmin(z)] > y[k]


def test_heart_tissues_and_orientation():
    vol = heart(0, (48, 64, 64))
    data = vol.numpy()
    D, H, W = data.shape
    bright = data > 0.7
    assert 0.005 < bright.mean() < 0.08  # chambers + arteries: a few per cent of the chest box
    lungs = (data < 0.12)[:, H // 3 : 2 * H // 3, W // 8 : 7 * W // 8]
    assert lungs.mean() > 0.25  # dark lungs fill much of the mid chest
    # the heart (lower half) lies left of the midline; the descending aorta is posterior-left at the bottom
    _, _, x = np.nonzero(bright[:, : H // 2])
    assert x.mean() > (W - 1) / 2
    z, _, x = np.nonzero(bright[:, : H // 5])
    assert z.mean() < (D - 1) / 2 and x.mean() > (W - 1) / 2
    # blood pool intensity in the chambers matches the table (bias field and noise included)
    pool = data[bright[:, :, :]]
    assert abs(np.median(pool) - HEART_TISSUES["blood_pool"]) < 0.12


def test_tissue_tables_documented():
    """Every tissue of the intensity tables is listed, with its value, in its module's docstring."""
    for mod_name, table in (("data_gen.phantoms.head", HEAD_TISSUES), ("data_gen.phantoms.heart", HEART_TISSUES)):
        doc = importlib.import_module(mod_name).__doc__
        for tissue, value in table.items():
            assert 0.0 <= value <= 1.0
            assert tissue in doc and f"{value:.2f}" in doc, tissue
