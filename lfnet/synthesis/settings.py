"""The synthesis options in one object: :class:`SynthesisSettings` (DESIGN §6), like :class:`RenderSettings` for
the marcher.

``synthesise(volume, tf, camera, settings=SynthesisSettings(...))`` reads every option from it; the older keyword
form (``synthesise(..., heuristic=..., recast=..., layers=...)``) builds the same object, and keywords given beside
a ``SynthesisSettings`` replace its fields. Hydra builds it from the ``synthesis`` config group
(``conf/synthesis/default.yaml``, whose keys sit at the top level of every command's config, so
``lfnet-synth recast=0.05 references=auto`` keeps working) through :func:`lfnet.config.scene.build_synthesis`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from lfnet.render import HEURISTICS, LayerSettings, RenderSettings
from lfnet.synthesis.check import DEFAULT_CHECK_RAYS, parse_check_rays
from lfnet.synthesis.recast import parse_recast
from lfnet.synthesis.reliability import ReliabilitySettings

__all__ = ["LAYER_FORMS", "REFERENCE_FORMS", "SynthesisSettings", "parse_layers", "parse_references", "parse_target"]

LAYER_FORMS = "an integer in [1, 8] or 'auto'"

REFERENCE_FORMS = "a positive integer (1: one reference view, the paper's synthesis) or 'auto'"
_DEPTH_PATHS = ("auto", "zbuffer", "linear")
_BACKENDS = ("auto", "numba", "torch")
_WARP_BACKENDS = ("auto", "numba", "kornia")


def parse_references(value) -> int | str:
    """``references``: a positive integer or ``"auto"``.

    >>> parse_references("3"), parse_references(1), parse_references("auto")
    (3, 1, 'auto')

    Raises:
        ValueError: ``0``, a negative or non-integer number, or another string, in one line.
    """
    if isinstance(value, str):
        v = value.strip().lower()
        if v == "auto":
            return "auto"
        if v.lstrip("+").isdigit():
            value = int(v)
        else:
            raise ValueError(f"references must be {REFERENCE_FORMS}; got {value!r}")
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"references must be {REFERENCE_FORMS}; got {value!r}")
    return value


def _positive(name: str, value) -> float | None:
    if value is None:
        return None
    if isinstance(value, str):
        v = value.strip().lower().removesuffix("db").removesuffix("ms").strip()
        try:
            value = float(v)
        except ValueError:
            raise ValueError(f"{name} must be a positive number; got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive number; got {value!r}")
    return float(value)


def parse_target(target_psnr=None, budget_ms=None) -> tuple[str, float] | None:
    """``("psnr", P)``, ``("budget", T)`` or ``None``.

    >>> parse_target(35), parse_target(budget_ms="300ms"), parse_target()
    (('psnr', 35.0), ('budget', 300.0), None)

    Raises:
        ValueError: both given, or a value that is not a positive number, in one line.
    """
    p, t = _positive("target_psnr", target_psnr), _positive("budget_ms", budget_ms)
    if p is not None and t is not None:
        raise ValueError(f"give target_psnr or budget_ms, not both (got {p:g} dB and {t:g} ms)")
    if p is not None:
        return ("psnr", p)
    return ("budget", t) if t is not None else None


def parse_layers(value) -> int | str:
    """``layers``: an integer in [1, 8] or ``"auto"``.

    >>> parse_layers("2"), parse_layers(1), parse_layers("AUTO")
    (2, 1, 'auto')

    Raises:
        ValueError: anything else, in one line.
    """
    if isinstance(value, str):
        v = value.strip().lower()
        if v == "auto":
            return "auto"
        if not v.lstrip("+").isdigit():
            raise ValueError(f"layers must be {LAYER_FORMS}; got {value!r}")
        value = int(v)
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or not (1 <= value <= 8):
        raise ValueError(f"layers must be {LAYER_FORMS}; got {value!r}")
    return value


@dataclass(frozen=True)
class SynthesisSettings:
    """Every option of one synthesis (:func:`lfnet.synthesis.pipeline.synthesise` documents each in full).

    Args:
        heuristic: the depth heuristic (:data:`lfnet.render.HEURISTICS`).
        refine_steps: fixed-point refinement steps of the warp (0: the paper's single read).
        depth_path: ``"zbuffer"``, ``"linear"`` or ``"auto"``.
        recast: ``0``, a fraction in (0, 1] or ``"auto"`` (:func:`lfnet.synthesis.recast.parse_recast`).
        reliability: the reliability terms' thresholds (``None``: the defaults).
        layers: K depth layers per reference ray (1–8; 1: single depth) or ``"auto"`` (K from a probe of how much
            colour lies behind the first layer, :func:`lfnet.synthesis.planner.auto_layer_count`).
        layering: the other layer settings (``max_layers`` is set from ``layers``).
        references: how many reference views are ray-cast and blended (:mod:`lfnet.synthesis.references`):
            ``1`` (today's synthesis), ``N`` or ``"auto"``.
        mask: a learned reliability mask (:func:`lfnet.learn.mask.load_mask`) that ranks the re-cast pixels
            (``None``: the analytic score).
        render: the render settings of every reference cast and re-cast ray (``None``: the defaults).
        render_backend: ``"auto"``, ``"numba"`` or ``"torch"``.
        warp_backend: ``"auto"``, ``"numba"`` or ``"kornia"``.
        target_psnr: plan the synthesis (:mod:`lfnet.synthesis.planner`): the fastest light field predicted to reach
            this PSNR (dB) against the exact one; ``None``: no plan.
        budget_ms: plan for the best predicted light field within this many ms on this machine (not with
            ``target_psnr``).
        predict: predict the light field's error against the exact one (:mod:`lfnet.synthesis.predicted_error`;
            ``SynthesisResult.predicted``); it tracks the front in the reference cast, and is not a timed stage.
        check_rays: the check's ray budget (:mod:`lfnet.synthesis.check`: the PSNR against the exact light field
            estimated from sampled exact rays, with a 95 % interval; ``SynthesisResult.check``); ``0``: no check.
            Not a timed stage either.

    >>> SynthesisSettings(recast="0.05", references="2").recast, SynthesisSettings(references="2").references
    (0.05, 2)
    """

    heuristic: str = "two_layer"
    refine_steps: int = 0
    depth_path: str = "auto"
    recast: float | str = 0.0
    reliability: ReliabilitySettings | None = None
    layers: int = 1
    layering: LayerSettings | None = None
    references: int | str = 1
    mask: object | None = None
    render: RenderSettings | None = None
    render_backend: str = "auto"
    warp_backend: str = "auto"
    predict: bool = True
    target_psnr: float | None = None
    budget_ms: float | None = None
    check_rays: int = DEFAULT_CHECK_RAYS

    def __post_init__(self) -> None:
        if self.heuristic not in HEURISTICS:
            raise ValueError(f"unknown depth heuristic {self.heuristic!r}; known: {', '.join(HEURISTICS)}")
        if self.depth_path not in _DEPTH_PATHS:
            raise ValueError(f"depth_path must be 'auto', 'zbuffer' or 'linear'; got {self.depth_path!r}")
        if isinstance(self.refine_steps, bool) or not isinstance(self.refine_steps, int) or self.refine_steps < 0:
            raise ValueError(f"refine_steps must be an integer >= 0; got {self.refine_steps!r}")
        object.__setattr__(self, "layers", parse_layers(self.layers))
        # one line for both, a negative or a non-number; the fields keep the parsed numbers
        kind, value = parse_target(self.target_psnr, self.budget_ms) or (None, None)
        object.__setattr__(self, "target_psnr", value if kind == "psnr" else None)
        object.__setattr__(self, "budget_ms", value if kind == "budget" else None)
        if not isinstance(self.predict, bool):
            raise ValueError(f"predict must be true or false; got {self.predict!r}")
        if self.render_backend not in _BACKENDS:
            raise ValueError(f"render_backend must be one of {_BACKENDS}; got {self.render_backend!r}")
        if self.warp_backend not in _WARP_BACKENDS:
            raise ValueError(f"warp_backend must be one of {_WARP_BACKENDS}; got {self.warp_backend!r}")
        for name, kind in (("reliability", ReliabilitySettings), ("layering", LayerSettings),
                           ("render", RenderSettings)):  # fmt: skip
            v = getattr(self, name)
            if v is not None and not isinstance(v, kind):
                raise TypeError(f"SynthesisSettings.{name} must be a {kind.__name__} or None; got {type(v).__name__}")
        object.__setattr__(self, "recast", parse_recast(self.recast))
        object.__setattr__(self, "check_rays", parse_check_rays(self.check_rays))
        object.__setattr__(self, "references", parse_references(self.references))

    def replace(self, **changes) -> SynthesisSettings:
        """A copy with ``changes`` (unknown names fail in one line)."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise TypeError(f"unknown synthesis option(s) {unknown}; known: {', '.join(self.field_names())}")
        return dataclasses.replace(self, **changes)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    def layer_settings(self) -> LayerSettings | None:
        """The layer settings for ``layers`` (``None``: single-depth synthesis; ``auto`` must be resolved first)."""
        if self.layers == "auto":
            raise ValueError("layers='auto' is resolved by synthesise() from its probe; give an integer here")
        if self.layers == 1:
            return None
        base = self.layering or LayerSettings()
        return LayerSettings(**{**base.__dict__, "max_layers": self.layers})
