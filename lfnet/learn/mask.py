"""A learned reliability mask: a small CNN that predicts, per target pixel, how wrong the warp is there.

Selective re-casting (:mod:`lfnet.synthesis.recast`) ray-casts the pixels with the highest reliability score.
The analytic score (:mod:`lfnet.synthesis.reliability`) is a hand-made estimate of the misplacement; this module
learns the warp's **squared colour error** ``e = Σ_rgb (warped − truth)²`` from what synthesis has without the
truth, so that the budget goes where the error is.

Features (:func:`mask_features`, :data:`FEATURES`), per non-reference view, all at the target pixel ``t``:
the warped colour; the disparity the warp used ``d(t)`` and the ray's front ``d_front(t)`` (the ``first_hit``
heuristic); at the position the warp reads (the same backward warp applied to ``d``, ``d_front`` and the
reference's colour contrast) those two disparities and the contrast; the analytic terms (disocclusion,
footprint, outside, each over its threshold, ``log1p``), a front-to-depth misplacement ``|d_front − d|·|Δ|``
at the read, the analytic score (``log1p``), the view's offset ``(Δcol, Δrow, |Δ|)``, and how much the colour
depends on the depth: the largest channel difference between the warp and the same warp with ``d_front``, and
with two fixed-point refinement steps. No accumulated
opacity: the data sets store none, so the transparency term (which needs it) is left out here.

The network (:class:`MaskNet`: a few 3×3 convolutions over each view next to a per-pixel linear model that
starts as the analytic ranking) outputs ``log ê``; the re-cast score is
``ê / error_threshold`` (so ``recast=auto`` re-casts pixels predicted at least that wrong), 0 on the reference
view. Training: :mod:`lfnet.learn.mask_module` (``lfnet-train experiment=mask_head``); loading:
:func:`load_mask`.
"""

from __future__ import annotations

import math
import os

import torch
from torch import nn

from lfnet.lightfield import reference_index, reference_view, view_offsets
from lfnet.synthesis.reliability import ReliabilitySettings, contrast_weight, reliability_score_and_terms
from lfnet.synthesis.warp import warp_light_field

__all__ = ["FEATURES", "MASKS", "MaskNet", "load_mask", "mask_features", "psnr_after_recast", "view_error"]

#: the feature channels of :func:`mask_features`, in order
FEATURES = (
    "warped_r", "warped_g", "warped_b", "disparity", "front_disparity", "read_disparity", "read_front_disparity",
    "read_contrast", "disocclusion", "footprint", "outside", "front_misplacement", "analytic_score",
    "offset_col", "offset_row", "offset_norm", "front_warp_difference", "refined_warp_difference",
)  # fmt: skip
#: ``mask=`` values of ``lfnet-synth``
MASKS = ("analytic", "learned")


def mask_features(
    warped: torch.Tensor,
    reference: torch.Tensor,
    disparity: torch.Tensor,
    front_disparity: torch.Tensor | None,
    grid: tuple[int, int],
    disp_scale: float = 1.0,
    settings: ReliabilitySettings | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The learned mask's inputs for every view, and the analytic score they include.

    Args:
        warped: ``[V, 3, H, W]`` the warped light field (before any re-casting).
        reference: ``[3, H, W]`` the ray-cast reference view.
        disparity: ``[1, H, W]`` the disparity the warp used (pixels per grid step).
        front_disparity: ``[1, H, W]`` the ``first_hit`` heuristic's disparity (``None``: ``disparity``).
        grid: ``(rows, cols)``.
        disp_scale: multiplies the disparity channels.
        settings: the reliability thresholds used as the terms' units (default :class:`ReliabilitySettings`).

    Returns:
        ``(features [V, len(FEATURES), H, W], analytic score [V, H, W])``, float32 on the CPU; the analytic score
        is :func:`lfnet.synthesis.reliability.reliability_score` without accumulated opacity.
    """
    s = settings or ReliabilitySettings()
    V, _, H, W = warped.shape
    cpu = dict(device="cpu", dtype=torch.float32)
    d = disparity.detach().reshape(1, H, W).to(**cpu)
    f = d if front_disparity is None else front_disparity.detach().reshape(1, H, W).to(**cpu)
    ref = reference.detach().reshape(3, H, W).to(**cpu)
    score, terms = reliability_score_and_terms(d, grid, f, None, s, ref)
    contrast = torch.from_numpy(contrast_weight(ref, s.contrast_min, (H, W)))[None]
    aux = torch.cat([d, f, contrast])[None]  # [1, 3, H, W]: what the warp reads, warped like the colour
    rix = reference_index(grid)
    read = warp_light_field(aux, d[None], grid=grid, ref_index=rix)[0]  # [V, 3, H, W]
    w = warped.detach().to(**cpu).reshape(V, 3, H, W)
    # how much the colour depends on the depth: the warp with the ray's front, and with two refinement steps
    by_front = warp_light_field(ref[None], f[None], grid=grid, ref_index=rix)[0]
    refined = warp_light_field(ref[None], d[None], grid=grid, ref_index=rix, refine_steps=2)[0]
    shifts = view_offsets(grid, dtype=torch.float32)  # [V, 2]
    mag = shifts.norm(dim=1)
    th = torch.tensor(s.thresholds(), dtype=torch.float32)
    plane = torch.ones(V, 1, H, W)
    front_mis = (read[:, 1] - read[:, 0]).abs() * mag[:, None, None] / s.transparency_px
    scale = max(1.0, float(mag.max()))
    feats = torch.cat(
        [
            w,
            disp_scale * d.expand(V, 1, H, W),
            disp_scale * f.expand(V, 1, H, W),
            disp_scale * read[:, :2],
            read[:, 2:3],
            torch.log1p(terms[[0, 1, 3]] / th[[0, 1, 3], None, None, None]).permute(1, 0, 2, 3),
            torch.log1p(front_mis)[:, None],
            torch.log1p(score)[:, None],
            plane * (shifts[:, 0] / scale)[:, None, None, None],
            plane * (shifts[:, 1] / scale)[:, None, None, None],
            plane * (mag / scale)[:, None, None, None],
            (by_front - w).abs().amax(dim=1, keepdim=True),
            (refined - w).abs().amax(dim=1, keepdim=True),
        ],
        dim=1,
    )
    return feats.contiguous(), score


def view_error(warped: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """``[..., H, W]``: the squared colour error summed over RGB (what the mask learns, and the oracle ranks)."""
    return (warped.float() - truth.float()).pow(2).sum(dim=-3)


def psnr_after_recast(warped: torch.Tensor, truth: torch.Tensor, flat: torch.Tensor, ref_view: int) -> float:
    """The light field's PSNR (mean over the non-reference views, the project's convention) after the pixels
    ``flat`` (flat ``v·H·W + y·W + x`` indices) take their exact, ray-cast value ``truth``."""
    from lfnet.metrics import psnr, summarise

    V, C, H, W = truth.shape
    out = warped.detach().float().clone().reshape(V, C, H * W)
    v, p = flat // (H * W), flat % (H * W)
    out[v, :, p] = truth.float().reshape(V, C, H * W)[v, :, p]
    return float(summarise(psnr(out.reshape(V, C, H, W), truth.float()), exclude=ref_view).mean)


class MaskNet(nn.Module):
    """Predicts ``log`` of the warp's squared colour error per pixel from :func:`mask_features`.

    Args:
        grid: ``(rows, cols)`` the mask is trained for (its offset features are in grid steps).
        n_feats: channels of the hidden convolutions.
        n_layers: 3×3 convolutions (the receptive field is ``2·n_layers + 1`` pixels).
        error_threshold: the squared colour error at which the score is 1 (``recast=auto``); the default,
            0.0075, is an RMS error of 0.05 per channel.
        disp_scale: multiplies the disparity features.
        chunk_views: views per forward pass in :meth:`score` (bounds the memory at large views).
    """

    def __init__(
        self,
        grid: tuple[int, int] = (8, 8),
        n_feats: int = 16,
        n_layers: int = 4,
        error_threshold: float = 0.0075,
        disp_scale: float = 1.0,
        chunk_views: int = 16,
    ) -> None:
        super().__init__()
        if n_layers < 1 or n_feats < 1:
            raise ValueError(f"n_layers and n_feats must be >= 1; got {n_layers}, {n_feats}")
        if not (math.isfinite(error_threshold) and error_threshold > 0):
            raise ValueError(f"error_threshold must be a positive squared error; got {error_threshold}")
        self.grid = tuple(int(g) for g in grid)
        self.error_threshold = float(error_threshold)
        self.disp_scale = float(disp_scale)
        self.chunk_views = max(1, int(chunk_views))
        layers: list[nn.Module] = []
        c = len(FEATURES)
        for _ in range(n_layers - 1):
            layers += [nn.Conv2d(c, n_feats, 3, padding=1, padding_mode="replicate"), nn.ELU()]
            c = n_feats
        layers.append(nn.Conv2d(c, 1, 3, padding=1, padding_mode="replicate"))
        self.body = nn.Sequential(*layers)
        # a per-pixel linear model of the features next to the CNN; it starts as the analytic ranking (log ê grows
        # with log1p(analytic score) from a typical warp error of 1e-3) and the CNN's output layer starts at zero,
        # so training starts from the hand-made mask instead of from a random one
        self.linear = nn.Conv2d(len(FEATURES), 1, 1)
        with torch.no_grad():
            self.body[-1].weight.zero_()
            self.body[-1].bias.zero_()
            self.linear.weight.zero_()
            self.linear.weight[0, FEATURES.index("analytic_score")] = 2.0
            self.linear.bias.fill_(math.log(1e-3))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """``[N, len(FEATURES), H, W]`` → ``[N, H, W]`` predicted ``log`` squared colour error."""
        if features.ndim != 4 or features.shape[1] != len(FEATURES):
            raise ValueError(f"features must be [N, {len(FEATURES)}, H, W]; got {tuple(features.shape)}")
        return (self.linear(features) + self.body(features))[:, 0]

    def features(self, warped, reference, disparity, front_disparity=None, grid=None):
        """:func:`mask_features` with this network's ``disp_scale`` (``grid``: default the network's)."""
        grid = self.grid if grid is None else tuple(grid)
        return mask_features(warped, reference, disparity, front_disparity, grid, self.disp_scale)

    @torch.no_grad()
    def score(
        self,
        warped: torch.Tensor,
        reference: torch.Tensor,
        disparity: torch.Tensor,
        front_disparity: torch.Tensor | None = None,
        grid: tuple[int, int] | None = None,
    ) -> torch.Tensor:
        """The re-cast score ``[V, H, W]`` (float32, CPU): predicted squared error / ``error_threshold``, 0 on the
        reference view (which is never re-cast). Arguments as :func:`mask_features`.

        Raises:
            ValueError: when ``grid`` is not the grid the mask was trained for.
        """
        grid = self.grid if grid is None else tuple(int(g) for g in grid)
        if grid != self.grid:
            raise ValueError(f"the learned mask is for a {self.grid} grid; the light field has {grid}")
        feats, _ = self.features(warped, reference, disparity, front_disparity, grid)
        V, _, H, W = feats.shape
        rv = reference_view(grid)
        out = torch.zeros(V, H, W)
        dev = next(self.parameters()).device
        views = [v for v in range(V) if v != rv]
        for k in range(0, len(views), self.chunk_views):
            idx = views[k : k + self.chunk_views]
            out[idx] = self(feats[idx].to(dev)).float().exp().cpu() / self.error_threshold
        return out


def load_mask(path: str | os.PathLike | None, map_location: str | torch.device = "cpu") -> MaskNet:
    """A trained :class:`MaskNet` from an ``lfnet-train experiment=mask_head`` checkpoint, in eval mode.

    Raises:
        ValueError: no path given, or the file is not a mask checkpoint (e.g. a residual network's).
        FileNotFoundError: no file at ``path``.
    """
    if path is None or str(path) in ("", "None", "null"):
        raise ValueError("mask=learned needs mask_checkpoint=PATH (a checkpoint of lfnet-train experiment=mask_head)")
    from lfnet.learn.models import load_network

    net = load_network(path, map_location=map_location, channels_last=False)
    if not isinstance(net, MaskNet):
        raise ValueError(
            f"{path} holds a {type(net).__name__}, not a learned reliability mask (MaskNet); train one with "
            "lfnet-train experiment=mask_head"
        )
    return net
