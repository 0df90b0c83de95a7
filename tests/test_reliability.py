"""The reliability terms on disparity maps whose warp errors are known by hand, and the re-cast selection."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from lfnet.synthesis.recast import oracle_pixels, parse_recast, select_pixels, write_pixels
from lfnet.synthesis.reliability import TERMS, ReliabilitySettings, reliability_score, reliability_terms

H, W = 16, 32


def _step_disparity(near: float = 2.0, far: float = 0.5) -> torch.Tensor:
    """A near plane on the left half (x < 16) in front of a far plane on the right half."""
    d = torch.full((1, H, W), far)
    d[..., : W // 2] = near
    return d


def test_terms_on_a_disparity_step_are_where_the_warp_fails():
    t = reliability_terms(_step_disparity(), (1, 3))  # views Δcol = −1, 0, +1
    assert t.shape == (4, 3, H, W)
    dis, foot, trans, out = (t[TERMS.index(k)] for k in TERMS)
    row = 8
    # the reference view is exact
    assert torch.count_nonzero(t[:, 1]) == 0
    # Δcol = +1: the warp reads ref(x + d); the near plane moves 2 px left, the far one 0.5 px: the band the near
    # plane uncovers (x = 14, 15) receives no reference pixel (x = 15 only half of one): holes
    assert dis[2, row, 14] == 8.0 and dis[2, row, 15] == 8.0
    assert torch.count_nonzero(dis[2, row, :14]) == 0 and torch.count_nonzero(dis[2, row, 16:31]) == 0
    # Δcol = −1: the near plane moves 2 px right over the far plane (x = 16, 17): an occlusion conflict of
    # (2 − 0.5)·1 px; at the left border nothing lands on x = 0, 1 (revealed from outside the image)
    assert dis[0, row, 16].item() == pytest.approx(1.5) and dis[0, row, 17].item() == pytest.approx(1.5)
    assert dis[0, row, 0] == 8.0 and dis[0, row, 1] == 8.0
    # the footprint of the read at x = 16 (ref(15.5)) straddles the step: 1.5 px
    assert foot[0, row, 16].item() == pytest.approx(1.5) and torch.count_nonzero(foot[0, row]) == 1
    # the reads left of the image: 2 and 1 px outside
    assert out[0, row, :3].tolist() == [2.0, 1.0, 0.0]
    # no transparency without a front depth
    assert torch.count_nonzero(trans) == 0


def test_transparency_term_needs_partial_opacity_and_a_separate_front():
    d = torch.full((1, H, W), 1.0)
    front = torch.full((1, H, W), 1.0)
    front[..., 4:8, :] = 3.0  # a semi-transparent front 2 px of disparity ahead on rows 4..7
    alpha = torch.full((1, H, W), 0.5)
    alpha[..., 6:8, :] = 1.0  # rows 6, 7 are opaque: their colour comes from the surface
    t = reliability_terms(d, (1, 3), front, alpha)[TERMS.index("transparency")]
    assert t[2, 4, 10].item() == pytest.approx(2.0) and t[2, 5, 10].item() == pytest.approx(2.0)
    assert t[2, 6, 10] == 0 and t[2, 2, 10] == 0


def test_score_is_the_largest_term_over_its_threshold():
    s = ReliabilitySettings(disocclusion_px=0.5, footprint_px=3.0, outside_px=4.0, method="splat")
    d = _step_disparity()
    score = reliability_score(d, (1, 3), settings=s)
    terms = reliability_terms(d, (1, 3), settings=s)
    th = torch.tensor(s.thresholds(), dtype=torch.float32).reshape(4, 1, 1, 1)
    torch.testing.assert_close(score, (terms / th).amax(0))
    assert score[0, 8, 16].item() == pytest.approx(3.0)  # the conflict (1.5 / 0.5) beats the footprint (1.5 / 3)


def test_the_gather_score_flags_what_the_splat_flags_on_a_step():
    """Holes (the read lands on the far plane), the conflict (the near plane lands on the far one) and the border:
    the same pixels at score ≥ 1 in both, the conflict at the same value, nothing on the flat planes."""
    d = _step_disparity()
    splat = reliability_score(d, (1, 3), settings=ReliabilitySettings(method="splat"))
    unbalanced = ReliabilitySettings(method="gather", saturate=0.0, view_balance=0.0)  # in the thresholds' units
    gather = reliability_score(d, (1, 3), settings=unbalanced)
    assert torch.equal(splat >= 1, gather >= 1) and int((gather >= 1).sum()) > 0
    # saturating at S maps a score x to x·S / (S + x), the same order on a flat weight
    saturated = reliability_score(d, (1, 3), settings=replace(unbalanced, saturate=2.0))
    torch.testing.assert_close(saturated, gather * 2.0 / (2.0 + gather))
    row = 8
    assert gather[0, row, 16].item() == pytest.approx(3.0) and gather[0, row, 17].item() == pytest.approx(3.0)
    assert gather[2, row, 14].item() == pytest.approx(3.0)  # a hole: 1.5 px between the planes' disparities
    assert torch.count_nonzero(gather[1]) == 0  # the reference view
    assert torch.count_nonzero(gather[0, row, 2:16]) == 0 and torch.count_nonzero(gather[2, row, 16:31]) == 0


def test_the_gather_score_finds_a_nearer_surface_several_probes_away():
    """A near strip lands 6 px away in the far view: the max filter's guess and its fixed-point probes find it."""
    d = torch.full((1, H, W), 0.0)
    d[..., 20:24] = 3.0  # a near strip, 3 px per grid step in front
    gather = reliability_score(d, (1, 3), settings=ReliabilitySettings(method="gather", view_balance=0.0))
    # Δcol = −1: the strip moves 3 px right, onto x = 23..26; the warp reads the far plane at x = 24..26
    assert (gather[0, 8, 24:27] >= 1).all()
    assert torch.count_nonzero(gather[0, 8, :17]) == 0


@pytest.mark.parametrize("bad", [{"footprint_px": 0.0}, {"min_coverage": 1.5}, {"alpha_low": 0.9, "alpha_high": 0.1},
                                 {"method": "guess"}, {"land_px": 0.0}, {"relocation": -1.0},
                                 {"view_balance": float("nan")}])  # fmt: skip
def test_bad_settings(bad):
    with pytest.raises(ValueError, match="reliability"):
        ReliabilitySettings(**bad)


def test_parse_recast_forms():
    assert parse_recast(0) == 0.0 and parse_recast("0") == 0.0 and parse_recast(1) == 1.0
    assert parse_recast(0.05) == 0.05 and parse_recast("AUTO") == "auto"
    for bad in (-0.1, 1.5, "sometimes", float("nan"), True):
        with pytest.raises(ValueError, match=r"recast must be 0 \(off\), a fraction .* or 'auto'; got"):
            parse_recast(bad)


def test_select_pixels_by_budget_and_threshold_never_the_reference():
    score = torch.zeros(3, 2, 2)
    score[0, 0, 1], score[2, 1, 1], score[2, 0, 0] = 5.0, 3.0, 0.5
    score[1] = 100.0  # the reference view: never re-cast
    assert select_pixels(score, 0.0, 1).numel() == 0
    assert select_pixels(score, 2 / 8, 1).tolist() == [1, 11]  # the two highest of the 8 candidates
    assert select_pixels(score, "auto", 1).tolist() == [1, 11]  # score >= 1
    all_ = select_pixels(score, 1.0, 1)
    assert all_.tolist() == [0, 1, 2, 3, 8, 9, 10, 11]


def test_oracle_picks_the_largest_true_errors_and_write_pixels_places_them():
    truth = torch.zeros(3, 3, 2, 2)
    warped = truth.clone()
    warped[0, :, 1, 0] = 0.5
    warped[2, 1, 0, 1] = 0.1
    flat = oracle_pixels(warped, truth, 1 / 8, reference_view=1)
    assert flat.tolist() == [2]  # view 0, (y, x) = (1, 0)
    fixed = write_pixels(warped.clone(), flat, truth.reshape(3, 3, 4)[0, :, 2][None])
    assert fixed[0, :, 1, 0].tolist() == [0.0, 0.0, 0.0] and fixed[2, 1, 0, 1].item() == pytest.approx(0.1)


def test_auto_method_ranks_budgets_by_the_gather_and_thresholds_by_the_splat():
    from lfnet.synthesis.reliability import score_settings

    assert score_settings(None, ranking_only=True).method == "gather"
    assert score_settings(None, ranking_only=False).method == "splat"
    assert score_settings(ReliabilitySettings(method="splat"), ranking_only=True).method == "splat"
    d = _step_disparity()
    default = reliability_score(d, (1, 3))  # "auto" on its own: the calibrated splat
    torch.testing.assert_close(default, reliability_score(d, (1, 3), settings=ReliabilitySettings(method="splat")))


def test_a_thresholded_score_is_never_view_balanced():
    from lfnet.synthesis.reliability import score_settings

    forced = ReliabilitySettings(method="gather")
    assert score_settings(forced, ranking_only=True).view_balance == 1.0
    assert score_settings(forced, ranking_only=False).view_balance == 0.0


def _textured_scene(seed: int = 0):
    """A tilted, striped plane (the paper's read misplaces it) behind a near, striped square, on black."""
    g = torch.Generator().manual_seed(seed)
    h, w = 40, 48
    _, x = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    d = (0.2 + 0.02 * x)[None].clone()  # a ramp: d changes 0.02 px per grid step and pixel
    colour = torch.zeros(3, h, w)
    colour[:, 8:32, 6:42] = 0.5 + 0.4 * torch.sin(x[8:32, 6:42] * 1.3)  # stripes on the plane, black around it
    d[:, 14:22, 18:26] = 2.0  # the near square
    colour[:, 14:22, 18:26] = torch.rand(3, 8, 8, generator=g)
    return d, colour


def test_the_flat_read_shortcut_changes_no_score(monkeypatch):
    """Skipping reads whose one-colour neighbourhood covers every colour the terms read is exact: the score with
    the shortcut disabled is bit-identical, and the black border scores 0."""
    import numpy as np

    import lfnet.synthesis.gather_score as gs

    d, colour = _textured_scene()
    s = ReliabilitySettings(method="gather")
    fast = reliability_score(d, (3, 3), colour=colour, settings=s)
    monkeypatch.setattr(gs, "_flat_reach", lambda weight, has_colour: np.zeros(weight.shape, np.int32))
    slow = reliability_score(d, (3, 3), colour=colour, settings=s)
    assert torch.equal(fast, slow)
    assert int((fast == 0).sum()) > fast.numel() // 4 and int((fast > 0).sum()) > 0


def test_the_flat_reach_is_the_chessboard_distance_to_contrast():
    import numpy as np

    from lfnet.synthesis.gather_score import _flat_reach

    rng = np.random.default_rng(3)
    weight = (rng.random((23, 31)) > 0.97).astype(np.float32)
    weight[0, 0] = 1.0
    ys, xs = np.nonzero(weight)
    yy, xx = np.mgrid[0:23, 0:31]
    want = np.min(np.maximum(np.abs(yy[..., None] - ys), np.abs(xx[..., None] - xs)), axis=-1)  # by brute force
    np.testing.assert_array_equal(_flat_reach(weight, True), want)
    assert (_flat_reach(weight, False) == 0).all()  # without a colour image nothing is flat
    assert (_flat_reach(np.zeros((4, 5), np.float32), True) == 4 + 5).all()  # one colour everywhere


def test_the_relocation_is_the_colour_change_to_the_surface_that_lands(monkeypatch):
    """On a ramp the surface that lands on a pixel is the warp's fixed point: the relocation term (the score with
    it less the score without) is the squared colour change between the paper's read and the fixed point's read,
    over contrast_min² (the refined warp computes that read independently). Without the skip of landings within
    SKIP_PX of the read, which trades exactly this on fine stripes for time."""
    import lfnet.synthesis.gather_score as gs
    from lfnet.synthesis.warp import warp_light_field

    monkeypatch.setattr(gs, "SKIP_PX", 0.0)
    d, colour = _textured_scene()
    d = (0.2 + 0.06 * torch.arange(d.shape[-1], dtype=torch.float32)).expand_as(d).clone()  # one steep ramp
    grid = (1, 5)
    s = ReliabilitySettings(method="gather", view_balance=0.0, contrast_min=0.1)
    with_it = reliability_score(d, grid, colour=colour, settings=s)
    without = reliability_score(d, grid, colour=colour, settings=replace(s, relocation=0.0))
    plain = warp_light_field(colour[None], d[None], grid=grid)[0]
    fixed = warp_light_field(colour[None], d[None], grid=grid, refine_steps=30)[0]
    want = (fixed - plain).pow(2).sum(dim=1) / 0.1**2
    got = with_it - without
    inner = (slice(None), slice(10, 30), slice(10, 38))  # away from the clamped border
    assert float(want[inner].max()) > 1.0  # the stripes are misplaced by a visible amount
    # the search steps 0.5 px on nearest reads and interpolates the crossing: the same change to within a fifth
    assert float((got[inner] - want[inner]).abs().mean()) < 0.2 * float(want[inner].mean())
    assert torch.corrcoef(torch.stack([got[inner].reshape(-1), want[inner].reshape(-1)]))[0, 1] > 0.95


def test_the_view_balance_divides_each_view_by_its_mean_score():
    from lfnet.synthesis.gather_score import BALANCE_FLOOR

    d, colour = _textured_scene()
    s = ReliabilitySettings(method="gather")
    flat = reliability_score(d, (3, 3), colour=colour, settings=replace(s, view_balance=0.0))
    balanced = reliability_score(d, (3, 3), colour=colour, settings=s)
    mean = flat.double().mean(dim=(1, 2))
    mean = mean + BALANCE_FLOOR * mean.mean()
    want = torch.where(mean[:, None, None] > 0, flat.double() / mean[:, None, None], flat.double())
    torch.testing.assert_close(balanced.double(), want, rtol=1e-4, atol=1e-6)
    assert torch.count_nonzero(balanced[4]) == 0  # the reference view stays 0


def test_the_gather_reads_the_warps_colours_when_given_them():
    """Passing the warp's light field gives the score of reading the plain warp's colours again."""
    from lfnet.synthesis.warp import warp_light_field

    d, colour = _textured_scene()
    s = ReliabilitySettings(method="gather")
    warped = warp_light_field(colour[None], d[None], grid=(3, 3))[0]
    given = reliability_score(d, (3, 3), colour=colour, settings=s, warped=warped)
    torch.testing.assert_close(given, reliability_score(d, (3, 3), colour=colour, settings=s), rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match="warped"):
        reliability_score(d, (3, 3), colour=colour, settings=s, warped=warped[:4])


def _random_scene(seed: int, h: int, w: int, spread: float, offset: float, flat_share: float):
    import numpy as np

    rng = np.random.default_rng(seed)
    d = offset + spread * rng.random((1, h, w)).astype(np.float32)
    d[:, : h // 2] = offset  # a plane, and noise below it
    colour = rng.random((3, h, w)).astype(np.float32)
    colour[:, rng.random((h, w)) < flat_share] = 0.0  # black patches: the flat-read shortcut
    return torch.from_numpy(d), torch.from_numpy(colour)


def test_the_gather_score_is_finite_and_its_shortcuts_exact_on_any_scene(monkeypatch):
    """Random disparities (up to a spread of 60 px per grid step: the search's step cap), colours with black
    patches, grids of 1×2 to 5×5: finite, ≥ 0, 0 on the reference view, and the flat-read shortcut changes nothing."""
    import numpy as np
    from hypothesis import given, settings
    from hypothesis import strategies as st

    import lfnet.synthesis.gather_score as gs

    @settings(max_examples=25, deadline=None)
    @given(st.integers(0, 10_000), st.integers(2, 14), st.integers(2, 14), st.sampled_from([0.0, 0.3, 4.0, 60.0]),
           st.sampled_from([-3.0, 0.0, 1.5]), st.sampled_from([0.0, 0.5, 0.95]),
           st.sampled_from([(1, 2), (3, 3), (5, 5), (2, 4)]))  # fmt: skip
    def check(seed, h, w, spread, offset, flat_share, grid):
        d, colour = _random_scene(seed, h, w, spread, offset, flat_share)
        s = ReliabilitySettings(method="gather")
        score = reliability_score(d, grid, colour=colour, settings=s)
        assert bool(torch.isfinite(score).all()) and float(score.min()) >= 0.0
        assert torch.count_nonzero(score[(grid[0] // 2) * grid[1] + grid[1] // 2]) == 0
        with monkeypatch.context() as m:
            m.setattr(gs, "_flat_reach", lambda weight, has_colour: np.zeros(weight.shape, np.int32))
            assert torch.equal(score, reliability_score(d, grid, colour=colour, settings=s))

    check()
