"""Image-quality metrics with their conventions fixed in one place.

Conventions:
    - images are float RGB in [0, 1], ``[..., 3, H, W]``; data range 1;
    - PSNR = ``10·log10(1 / MSE)`` over all pixels and channels of one image (identical images: ``inf``);
    - SSIM equals scikit-image's ``structural_similarity(a, b, data_range=1, channel_axis=0,
      gaussian_weights=True, sigma=1.5, use_sample_covariance=False)``: an 11×11 Gaussian window (σ = 1.5,
      truncated at 3.5σ), K1 = 0.01, K2 = 0.03, the mean over the valid region, averaged over channels;
    - LPIPS uses the ``lpips`` package's AlexNet variant on inputs scaled to [−1, 1];
    - light-field means and standard deviations exclude the reference view (its error is zero by
      construction); per-view arrays are kept in view-index (grid) order.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import torch
import torch.nn.functional as F

__all__ = [
    "LPIPS_WEIGHTS_FILE",
    "LpipsMetric",
    "lightfield_scores",
    "psnr",
    "ssim",
    "summarise",
]

_SSIM_SIGMA = 1.5
_SSIM_RADIUS = int(3.5 * _SSIM_SIGMA + 0.5)  # scipy/skimage truncate=3.5 -> 5, an 11-tap window
_K1, _K2 = 0.01, 0.03
LPIPS_WEIGHTS_FILE = "alexnet-owt-7be5be79.pth"


def _check_pair(a: torch.Tensor, b: torch.Tensor) -> None:
    if a.shape != b.shape:
        raise ValueError(f"images must have the same shape; got {tuple(a.shape)} and {tuple(b.shape)}")
    if a.ndim < 3:
        raise ValueError(f"images must be [..., C, H, W]; got shape {tuple(a.shape)}")


def psnr(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """PSNR in dB per image over the last three axes ``[..., C, H, W]`` (data range 1).

    >>> float(psnr(torch.zeros(3, 4, 4), torch.full((3, 4, 4), 0.1)))
    20.0
    """
    _check_pair(a, b)
    mse = (a.double() - b.double()).pow(2).mean(dim=(-3, -2, -1))
    return (10.0 * torch.log10(1.0 / mse)).to(torch.float64)


def _gauss_window(device, dtype) -> torch.Tensor:
    x = torch.arange(-_SSIM_RADIUS, _SSIM_RADIUS + 1, device=device, dtype=dtype)
    w = torch.exp(-0.5 * (x / _SSIM_SIGMA) ** 2)
    return w / w.sum()


def ssim(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """SSIM per image over ``[..., C, H, W]``, matching scikit-image (see the module docstring).

    Raises:
        ValueError: when an image is smaller than the 11×11 window.
    """
    _check_pair(a, b)
    *lead, C, H, W = a.shape
    win = 2 * _SSIM_RADIUS + 1
    if H < win or W < win:
        raise ValueError(f"SSIM needs images of at least {win}×{win} pixels; got {H}×{W}")
    x = a.reshape(-1, 1, H, W).double()
    y = b.reshape(-1, 1, H, W).double()
    g = _gauss_window(x.device, x.dtype)
    kx, ky = g.view(1, 1, 1, -1), g.view(1, 1, -1, 1)

    def blur(t):  # separable 'valid' filtering = skimage's filtered image cropped by the window radius
        return F.conv2d(F.conv2d(t, kx), ky)

    mx, my = blur(x), blur(y)
    vx = blur(x * x) - mx * mx
    vy = blur(y * y) - my * my
    cxy = blur(x * y) - mx * my
    c1, c2 = _K1**2, _K2**2
    s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))
    per_channel = s.mean(dim=(-2, -1)).reshape(*lead, C)
    return per_channel.mean(dim=-1)


class LpipsMetric:
    """LPIPS (AlexNet) that never downloads: the backbone comes from the torch hub cache or not at all.

    Use :meth:`create`; check :attr:`available` and :attr:`reason` before calling.
    """

    def __init__(self, model: torch.nn.Module | None, reason: str | None = None) -> None:
        self.model = model
        self.reason = reason

    @property
    def available(self) -> bool:
        return self.model is not None

    @classmethod
    def create(cls, device: torch.device | str = "cpu", random_backbone: bool = False) -> LpipsMetric:
        """Build LPIPS from the cached AlexNet weights (``$TORCH_HOME/hub/checkpoints``).

        Args:
            random_backbone: use a randomly initialised backbone (tests only: values are not LPIPS).
        """
        try:
            import lpips
        except Exception as exc:  # torchvision mismatch etc.
            return cls(None, f"lpips cannot be imported ({type(exc).__name__}: {exc})")
        path = os.path.join(torch.hub.get_dir(), "checkpoints", LPIPS_WEIGHTS_FILE)
        if not random_backbone and not os.path.isfile(path):
            return cls(
                None,
                f"AlexNet weights not found at {path}; copy {LPIPS_WEIGHTS_FILE} there (torchvision's "
                "alexnet IMAGENET1K_V1) to enable LPIPS",
            )
        # pnet_rand=True builds the backbone without torchvision's download; we load the cached weights
        model = lpips.LPIPS(net="alex", pretrained=True, pnet_rand=True, verbose=False)
        if not random_backbone:
            state = torch.load(path, map_location="cpu", weights_only=True)
            feats = {k.removeprefix("features."): v for k, v in state.items() if k.startswith("features.")}
            layers = torch.nn.Sequential(*[m for s in _alex_slices(model) for m in s])
            layers.load_state_dict(feats, strict=True)
        model.eval().requires_grad_(False).to(device)
        return cls(model)

    @torch.no_grad()
    def __call__(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """LPIPS per image for ``[N, 3, H, W]`` tensors in [0, 1]."""
        if self.model is None:
            raise RuntimeError(f"LPIPS unavailable: {self.reason}")
        _check_pair(a, b)
        dev = next(self.model.parameters()).device
        out = self.model(a.to(dev).float() * 2 - 1, b.to(dev).float() * 2 - 1)
        return out.reshape(-1).double().cpu()


def _alex_slices(model) -> list:
    net = model.net
    return [getattr(net, f"slice{i}") for i in range(1, 6)]


@dataclass
class Summary:
    mean: float
    std: float
    n: int

    def to_dict(self) -> dict:
        return {"mean": self.mean, "std": self.std, "n": self.n}


def summarise(values, exclude=None) -> Summary:
    """Mean and (population) standard deviation of finite values, leaving out indices ``exclude``."""
    v = torch.as_tensor(values, dtype=torch.float64).reshape(-1)
    if exclude is not None:
        mask = torch.ones_like(v, dtype=torch.bool)
        mask[list(exclude) if not isinstance(exclude, int) else [exclude]] = False
        v = v[mask]
    v = v[torch.isfinite(v)]
    if v.numel() == 0:
        return Summary(math.nan, math.nan, 0)
    return Summary(float(v.mean()), float(v.std(unbiased=False)), int(v.numel()))


def lightfield_scores(pred: torch.Tensor, target: torch.Tensor, reference_view: int) -> dict:
    """PSNR and SSIM per view of one light field ``[V, 3, H, W]``; means exclude ``reference_view``.

    Returns:
        ``{"psnr": {"mean", "std", "n", "per_view"}, "ssim": {...}}``.
    """
    if pred.ndim != 4:
        raise ValueError(f"light fields must be [V, 3, H, W]; got {tuple(pred.shape)}")
    out = {}
    for name, fn in (("psnr", psnr), ("ssim", ssim)):
        per_view = fn(pred, target)
        out[name] = {**summarise(per_view, exclude=reference_view).to_dict(), "per_view": per_view.tolist()}
    return out
