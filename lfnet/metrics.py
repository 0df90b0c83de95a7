"""Image-quality metrics with their conventions fixed in one place.

Conventions:
    - images are float RGB in [0, 1], ``[..., 3, H, W]``; data range 1;
    - PSNR = ``10·log10(1 / MSE)`` over all pixels and channels of one image (identical images: ``inf``);
    - SSIM equals scikit-image's ``structural_similarity(a, b, data_range=1, channel_axis=0,
      gaussian_weights=True, sigma=1.5, use_sample_covariance=False)``: an 11×11 Gaussian window (σ = 1.5,
      truncated at 3.5σ), K1 = 0.01, K2 = 0.03, the mean over the valid region, averaged over channels;
    - LPIPS uses the ``lpips`` package's AlexNet variant on inputs scaled to [−1, 1];
    - ST-LPIPS (``st_lpips``) is the shift-tolerant AlexNet LPIPS of Ghildyal & Liu (ECCV 2022), with the
      checkpoint shipped in the ``stlpips-pytorch`` wheel, on the same [−1, 1] inputs (:class:`StLpipsMetric`);
    - light-field means and standard deviations exclude the reference view (its error is zero by
      construction); per-view arrays are kept in view-index (grid) order;
    - undefined scores are ``null`` with a reason, never NaN or Infinity (DESIGN §6): a lossless view's PSNR is
      ``null`` (``identical``) and is left out of the mean and counted; a mean with nothing to average is ``null``
      (``identical``, or ``no views besides the reference`` for a 1×1 grid) — see :func:`summarise`.
"""

from __future__ import annotations

import importlib.util
import math
import os
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "IDENTICAL",
    "LPIPS_WEIGHTS_FILE",
    "NO_VIEWS",
    "STLPIPS_MIN_SIZE",
    "STLPIPS_WEIGHTS",
    "UNDEFINED",
    "LpipsMetric",
    "StLpipsMetric",
    "lightfield_scores",
    "per_view_list",
    "psnr",
    "score_text",
    "ssim",
    "stlpips_weights_path",
    "summarise",
]

_SSIM_SIGMA = 1.5
_SSIM_RADIUS = int(3.5 * _SSIM_SIGMA + 0.5)  # scipy/skimage truncate=3.5 -> 5, an 11-tap window
_K1, _K2 = 0.01, 0.03
#: SSIM's window side in pixels: smaller views have no SSIM (``lightfield_scores`` reports it ``null`` with a reason)
SSIM_WINDOW = 2 * _SSIM_RADIUS + 1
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


class _OptionalMetric:
    """A learned metric that may be unavailable here (its weights are not on this machine): the network or
    ``None``, and the reason."""

    def __init__(self, model: torch.nn.Module | None, reason: str | None = None) -> None:
        self.model = model
        self.reason = reason

    @property
    def available(self) -> bool:
        return self.model is not None


class LpipsMetric(_OptionalMetric):
    """LPIPS (AlexNet) that never downloads: the backbone comes from the torch hub cache or not at all.

    Use :meth:`create`; check :attr:`available` and :attr:`reason` before calling.
    """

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


#: the AlexNet ST-LPIPS checkpoint (backbone and linear layers) inside the installed ``stlpips_pytorch`` package
STLPIPS_WEIGHTS = ("weights", "vST0.0", "alex_shift_tolerant.pth")
#: the smallest image side ST-LPIPS (alex) accepts: its blur-pool pads by reflection, which needs ≥ 3 pixels
#: after the third pooling (see :meth:`StLpipsMetric.__call__`)
STLPIPS_MIN_SIZE = 21


class _BlurPool(nn.Module):
    """Anti-aliased downsampling of ST-LPIPS (Zhang 2019's BlurPool as its authors configure it): reflection pad 2
    on every side, the binomial 3×3 filter ``[1, 2, 1]ᵀ[1, 2, 1] / 16`` per channel, stride 2."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        a = torch.tensor([1.0, 2.0, 1.0])
        filt = a[:, None] * a[None, :]
        self.register_buffer("filt", (filt / filt.sum()).expand(channels, 1, 3, 3).clone())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.conv2d(F.pad(x, (2, 2, 2, 2), mode="reflect"), self.filt, stride=2, groups=x.shape[1])


class _Lin(nn.Module):
    """LPIPS's per-layer weights: a 1×1 convolution to one channel (``model.1``: index 0 is a dropout in training)."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.model = nn.Sequential(nn.Identity(), nn.Conv2d(channels, 1, 1, bias=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(x)


class _StLpipsAlex(nn.Module):
    """The shift-tolerant AlexNet LPIPS network, built from plain modules so that nothing is downloaded.

    Module names follow the checkpoint (``scaling_layer.*``, ``net.slice{1..5}.{i}.*``, ``lin{0..4}.model.1.*``),
    so its state dict loads strictly. The backbone is the authors' ``shift_tolerant`` AlexNet: the first
    convolution at stride 1 and every stride replaced by a blur-pool after the activation.
    """

    CHANNELS = (64, 192, 384, 256, 256)

    def __init__(self) -> None:
        super().__init__()
        self.scaling_layer = nn.Module()
        self.scaling_layer.register_buffer("shift", torch.tensor([-0.030, -0.088, -0.188]).view(1, 3, 1, 1))
        self.scaling_layer.register_buffer("scale", torch.tensor([0.458, 0.448, 0.450]).view(1, 3, 1, 1))
        layers = {
            1: {0: nn.Conv2d(3, 64, 11, stride=1, padding=2), 1: _BlurPool(64), 2: nn.ReLU()},
            2: {3: nn.MaxPool2d(3, stride=1), 4: _BlurPool(64), 5: nn.Conv2d(64, 192, 5, padding=2), 6: nn.ReLU()},
            3: {7: nn.MaxPool2d(3, stride=1), 8: _BlurPool(192), 9: nn.Conv2d(192, 384, 3, padding=1), 10: nn.ReLU()},
            4: {11: nn.Conv2d(384, 256, 3, padding=1), 12: nn.ReLU()},
            5: {13: nn.Conv2d(256, 256, 3, padding=1), 14: nn.ReLU()},
        }
        self.net = nn.Module()
        for k, mods in layers.items():
            sl = nn.Sequential()
            for i, m in mods.items():
                sl.add_module(str(i), m)
            self.net.add_module(f"slice{k}", sl)
        for k, c in enumerate(self.CHANNELS):
            self.add_module(f"lin{k}", _Lin(c))

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        """The five unit-normalised feature maps of ``[N, 3, H, W]`` inputs in [−1, 1]."""
        sl = self.scaling_layer
        h, out = (x - sl.shift) / sl.scale, []
        for k in range(5):
            h = getattr(self.net, f"slice{k + 1}")(h)
            out.append(h / (h.pow(2).sum(dim=1, keepdim=True).sqrt() + 1e-10))  # unit length over channels
        return out

    def distance(self, f0: list[torch.Tensor], f1: list[torch.Tensor]) -> torch.Tensor:
        """ST-LPIPS per image from two :meth:`features` results → ``[N]``."""
        total = 0.0
        for k, (a, b) in enumerate(zip(f0, f1, strict=True)):
            total = total + getattr(self, f"lin{k}")((a - b) ** 2).mean(dim=(2, 3))
        return total.reshape(-1)

    def forward(self, x0: torch.Tensor, x1: torch.Tensor) -> torch.Tensor:
        """Distance per image of ``[N, 3, H, W]`` inputs in [−1, 1] → ``[N]``."""
        return self.distance(self.features(x0), self.features(x1))


def stlpips_weights_path() -> Path | None:
    """The shipped ST-LPIPS (alex) checkpoint of the installed ``stlpips_pytorch``, or ``None`` (nothing imported)."""
    spec = importlib.util.find_spec("stlpips_pytorch")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))).joinpath(*STLPIPS_WEIGHTS)
    return path if path.is_file() else None


class StLpipsMetric(_OptionalMetric):
    """ST-LPIPS (AlexNet, Ghildyal & Liu, ECCV 2022) from the checkpoint inside the ``stlpips-pytorch`` wheel.

    The network is built here (:class:`_StLpipsAlex`) and the shipped state dict loaded strictly; the package's own
    modules are not imported (they import IPython and torchsummary) and nothing is downloaded. It is reported
    as ``st_lpips``, next to and never instead of standard LPIPS. Use :meth:`create`; check :attr:`available` and
    :attr:`reason` before calling.
    """

    name = "st_lpips"

    @classmethod
    def create(cls, device: torch.device | str = "cpu") -> StLpipsMetric:
        """Build ST-LPIPS (alex) from the installed package's checkpoint, or say why it is unavailable."""
        path = stlpips_weights_path()
        if path is None:
            return cls(None, "the stlpips-pytorch package (with its alex_shift_tolerant.pth) is not installed")
        model = _StLpipsAlex()
        try:
            model.load_state_dict(torch.load(path, map_location="cpu", weights_only=True), strict=True)
        except Exception as exc:
            return cls(None, f"cannot load {path} ({type(exc).__name__}: {exc})")
        model.eval().requires_grad_(False).to(device)
        return cls(model)

    def _input(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != 3:
            raise ValueError(f"ST-LPIPS needs [N, 3, H, W] images; got shape {tuple(x.shape)}")
        if min(x.shape[-2:]) < STLPIPS_MIN_SIZE:
            raise ValueError(
                f"ST-LPIPS needs images of at least {STLPIPS_MIN_SIZE}×{STLPIPS_MIN_SIZE} pixels; "
                f"got {x.shape[-2]}×{x.shape[-1]}"
            )
        return x.to(self.model.scaling_layer.shift.device).float() * 2 - 1

    @torch.no_grad()
    def reference(self, b: torch.Tensor) -> list[torch.Tensor]:
        """The features of reference images ``b`` ``[N, 3, H, W]`` in [0, 1], to score several images against
        them (``self(a, b_features=...)``) without recomputing them."""
        if self.model is None:
            raise RuntimeError(f"ST-LPIPS unavailable: {self.reason}")
        return self.model.features(self._input(b))

    @torch.no_grad()
    def __call__(self, a: torch.Tensor, b: torch.Tensor | None = None, b_features=None) -> torch.Tensor:
        """ST-LPIPS per image for ``[N, 3, H, W]`` tensors in [0, 1] (float64 ``[N]``; identical images: 0).

        Args:
            a, b: the images to compare.
            b_features: :meth:`reference` of ``b``, given instead of ``b`` (the same values, ``b``'s half of the
                work saved).

        Raises:
            RuntimeError: when unavailable.
            ValueError: for images smaller than :data:`STLPIPS_MIN_SIZE` on a side, or of different shapes.
        """
        if self.model is None:
            raise RuntimeError(f"ST-LPIPS unavailable: {self.reason}")
        if (b is None) == (b_features is None):
            raise ValueError("give either b or b_features")
        if b is not None:
            _check_pair(a, b)
            b_features = self.model.features(self._input(b))
        fa = self.model.features(self._input(a))
        if [f.shape for f in fa] != [f.shape for f in b_features]:
            raise ValueError(f"images must have the same shape as the reference features; got {tuple(a.shape)}")
        return self.model.distance(fa, b_features).double().cpu()


#: why a score is ``null`` (DESIGN §6): every view scored is a lossless copy (PSNR ``+inf``) …
IDENTICAL = "identical"
#: … there is no view to score (a 1×1 grid: the reference is all there is) …
NO_VIEWS = "no views besides the reference"
#: … or the values are not numbers (a NaN input; never expected, kept visible rather than averaged)
UNDEFINED = "undefined (not a number)"


@dataclass
class Summary:
    """Mean, population standard deviation and count of the finite values; ``reason`` says why there were none.

    ``identical`` counts the values left out because they were ``+inf`` (PSNR of a lossless view).
    """

    mean: float
    std: float
    n: int
    reason: str | None = None
    identical: int = 0

    def to_dict(self) -> dict:
        """The JSON form: ``{"mean", "std", "n"}``, ``null`` mean and std with a ``"reason"`` when ``n == 0``, and
        ``"identical"`` (the lossless values left out) when there were any."""
        if self.n == 0:
            out = {"mean": None, "std": None, "n": 0, "reason": self.reason or NO_VIEWS}
        else:
            out = {"mean": self.mean, "std": self.std, "n": self.n}
        if self.identical:
            out["identical"] = self.identical
        return out


def summarise(values, exclude=None, reason: str | None = None) -> Summary:
    """Mean and (population) standard deviation of the finite values, leaving out indices ``exclude``.

    ``None`` entries (scores that were already undefined) are skipped; ``+inf`` entries (lossless views) are left
    out and counted in ``identical``. With nothing left the mean is NaN and ``reason`` says why: the given
    ``reason``, else :data:`NO_VIEWS` (nothing but excluded values), :data:`IDENTICAL` (only lossless values) or
    :data:`UNDEFINED`.

    >>> summarise([float("inf"), 20.0, float("inf")]).to_dict()
    {'mean': 20.0, 'std': 0.0, 'n': 1, 'identical': 2}
    >>> summarise([30.0], exclude=0).to_dict()
    {'mean': None, 'std': None, 'n': 0, 'reason': 'no views besides the reference'}
    """
    if isinstance(values, list | tuple):
        values = [math.nan if x is None else x for x in values]
    v = torch.as_tensor(values, dtype=torch.float64).reshape(-1)
    if exclude is not None:
        keep = torch.ones_like(v, dtype=torch.bool)
        keep[list(exclude) if not isinstance(exclude, int) else [exclude]] = False
        v = v[keep]
    identical = int((v == math.inf).sum())
    finite = v[torch.isfinite(v)]
    if finite.numel() == 0:
        if reason is None:
            reason = IDENTICAL if identical else NO_VIEWS if v.numel() == 0 else UNDEFINED
        return Summary(math.nan, math.nan, 0, reason, identical)
    return Summary(float(finite.mean()), float(finite.std(unbiased=False)), int(finite.numel()), None, identical)


def per_view_list(values) -> list[float | None]:
    """Per-view scores as JSON numbers: finite values as floats, ``+inf`` (lossless) and NaN as ``None``."""
    return [float(x) if math.isfinite(x) else None for x in torch.as_tensor(values, dtype=torch.float64).tolist()]


def lightfield_scores(pred: torch.Tensor, target: torch.Tensor, reference_view: int) -> dict:
    """PSNR and SSIM per view of one light field ``[V, 3, H, W]``; means exclude ``reference_view``.

    Views smaller than SSIM's window (:data:`SSIM_WINDOW`) get SSIM ``null`` with that reason instead of an error.
    Lossless views (PSNR ``+inf``) are ``null`` in ``per_view`` and listed in ``identical_views``; the mean leaves
    them out and counts them (``identical``). A score with nothing left to average is ``null`` with a ``reason``
    (:data:`IDENTICAL`, :data:`NO_VIEWS`), see :func:`summarise` and ``docs/conventions.md``.

    Returns:
        ``{"psnr": {"mean", "std", "n", "per_view", "identical_views"[, "identical"][, "reason"]}, "ssim": {...}}``.
    """
    if pred.ndim != 4:
        raise ValueError(f"light fields must be [V, 3, H, W]; got {tuple(pred.shape)}")
    out = {}
    for name, fn in (("psnr", psnr), ("ssim", ssim)):
        if name == "ssim" and min(pred.shape[-2:]) < SSIM_WINDOW:  # undefined, not an error after all the work
            h, w, k = pred.shape[-2], pred.shape[-1], SSIM_WINDOW
            reason = f"views of {h}×{w} px are smaller than SSIM's {k}×{k} window"
            out[name] = {**Summary(math.nan, math.nan, 0, reason).to_dict(), "per_view": [None] * pred.shape[0]}
            continue
        per_view = fn(pred, target)
        lossless = [i for i, x in enumerate(per_view.tolist()) if x == math.inf]
        out[name] = {**summarise(per_view, exclude=reference_view).to_dict(), "per_view": per_view_list(per_view)}
        if name == "psnr":
            out[name]["identical_views"] = lossless
    return out


def score_text(entry: dict | None, unit: str = "", fmt: str = ".2f") -> str:
    """A score for the console: ``"31.20 dB"``, or the reason in words when it is ``null``.

    >>> score_text({"mean": None, "reason": "identical"}, " dB")
    'n/a (every view scored is identical to the ray cast)'
    """
    if entry is None:
        return "n/a"
    if entry.get("mean") is not None:
        return f"{format(entry['mean'], fmt)}{unit}"
    reason = entry.get("reason") or UNDEFINED
    words = {IDENTICAL: "every view scored is identical to the ray cast", NO_VIEWS: "no views besides the reference"}
    return f"n/a ({words.get(reason, reason)})"
