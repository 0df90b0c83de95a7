"""Synthesis methods of ``lfnet-eval``: what each is, how it is parsed, built and run on a data-set sample.

A *method* turns a data-set sample (the stored reference view, its Z-buffers and the camera) into a light field:
warping alone with one depth heuristic, optionally with fixed-point refinement, optionally followed by a residual
network (a trained checkpoint or an untrained/identity network). Every method is scored against the stored,
ray-cast light field with :mod:`lfnet.metrics` — means and standard deviations over light fields of the per-light-
field mean over views, **excluding the reference view** (DESIGN §4); per-view arrays are means over light fields
in grid order. The timing of the paper's Table 1 for each method is in :mod:`lfnet.evaluation.timing`.

Method specs (strings; a dict with the fields of :class:`Method` does the same)::

    warp:two_layer            warping with the two_layer Z-buffer
    warp:threshold+refine2    ... with two fixed-point refinement steps
    ckpt:PATH                 a trained network (lfnet.learn.models.load_network) after the two_layer warp
    ckpt:PATH+threshold       ... after the threshold warp
    model:lfnet.learn.models.Identity   a network class built untrained for the data set's grid
    warp:two_layer+recast0.05 ... then 5 % of the pixels ray-cast exactly, ranked by the reliability score
    warp:two_layer+recastauto ... every pixel whose score is >= 1 (lfnet.synthesis.recast)
    warp:two_layer+recast0.05+learnedmask   ... ranked by the learned mask of ``mask_checkpoint`` (lfnet.learn.mask)
    warp:two_layer+refs2      two reference views ray-cast and blended (lfnet.synthesis.references)
    warp:two_layer+refsauto   ... as many as the scene's disparity spread asks for (can be combined with +recastF)
    plan:35dB                 the planner (lfnet.synthesis.planner): the fastest light field predicted to reach 35 dB
    plan:300ms                ... the best predicted within 300 ms on this machine (+HEURISTIC: its depth heuristic)

Re-casting methods re-render the sample's scene from its ids (``timing.scenes``, as the timing does): the stored
reference view, Z-buffers and camera give the score (without the transparency term: the data set stores no
accumulated opacity), the rebuilt volume, TF and generating render settings give the exact pixels. Methods with
several references (``+refsN``, ``+refsauto``) and planned methods (``plan:…``) synthesise from the rebuilt scene
entirely (:func:`lfnet.synthesis.pipeline.synthesise`): the data set stores one reference view. A learned
mask (``+learnedmask``; the checkpoint is ``lfnet-eval mask_checkpoint=PATH``) ranks the pixels from the warp, the
reference view and the ``two_layer``/``first_hit`` disparities instead.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import torch

from lfnet.render import HEURISTICS, render_rays
from lfnet.synthesis.disparity import zbuffer_to_disparity
from lfnet.synthesis.pipeline import FRONT_HEURISTIC, synthesise, warp_reference
from lfnet.synthesis.recast import parse_recast, select_pixels, write_pixels
from lfnet.synthesis.reliability import reliability_score, score_settings
from lfnet.synthesis.residual import apply_residual
from lfnet.synthesis.settings import SynthesisSettings, parse_references, parse_target

__all__ = ["Method", "build_model", "mask_model", "parse_method", "parse_methods", "predict"]


@dataclass(frozen=True)
class Method:
    """One synthesis method.

    Attributes:
        name: the label used in every output file.
        heuristic: the depth heuristic whose Z-buffer drives the warp.
        refine_steps: fixed-point refinement steps of the warp (0: the paper's single read).
        checkpoint: a trained network's file (read with ``lfnet.learn.models.load_network``).
        model: a network class path or a Hydra node (``_target_``) built untrained; ``grid`` is filled in.
        recast: selective exact re-casting after the warp (:func:`lfnet.synthesis.recast.parse_recast`).
        mask_checkpoint: a learned reliability mask that ranks the re-cast pixels (``None``: the analytic score).
        references: reference views ray-cast and blended (:func:`lfnet.synthesis.settings.parse_references`).
        target_psnr, budget_ms: a planned method's target (:mod:`lfnet.synthesis.planner`), else ``None``.
    """

    name: str
    heuristic: str = "two_layer"
    refine_steps: int = 0
    checkpoint: str | None = None
    model: object = None
    recast: float | str = 0
    mask_checkpoint: str | None = None
    references: int | str = 1
    target_psnr: float | None = None
    budget_ms: float | None = None

    @property
    def planned(self) -> bool:
        return self.target_psnr is not None or self.budget_ms is not None

    @property
    def needs_scene(self) -> bool:
        """Re-casting, several references and plans ray-cast from the rebuilt scene."""
        return bool(self.recast) or self.references != 1 or self.planned

    @property
    def kind(self) -> str:
        """``"warp"``, ``"ckpt"``, ``"model"`` or ``"plan"``."""
        if self.planned:
            return "plan"
        return "ckpt" if self.checkpoint else ("model" if self.model else "warp")

    @property
    def has_network(self) -> bool:
        return self.kind in ("ckpt", "model")

    @property
    def warp_key(self) -> tuple[str, int]:
        return self.heuristic, self.refine_steps

    def to_dict(self) -> dict:
        model = self.model if isinstance(self.model, str | type(None)) else dict(self.model)
        return {
            "name": self.name,
            "kind": self.kind,
            "heuristic": self.heuristic,
            "refine_steps": self.refine_steps,
            "checkpoint": self.checkpoint,
            "model": model,
            "recast": self.recast,
            "mask_checkpoint": self.mask_checkpoint,
            "references": self.references,
            "target_psnr": self.target_psnr,
            "budget_ms": self.budget_ms,
        }


def _check_method(m: Method) -> Method:
    if m.heuristic not in HEURISTICS:
        raise ValueError(f"method {m.name!r}: unknown depth heuristic {m.heuristic!r}; known: {', '.join(HEURISTICS)}")
    if m.refine_steps < 0:
        raise ValueError(f"method {m.name!r}: refine_steps must be >= 0; got {m.refine_steps}")
    if m.checkpoint and m.model:
        raise ValueError(f"method {m.name!r}: give either checkpoint or model, not both")
    try:
        parse_recast(m.recast)
    except ValueError as exc:
        raise ValueError(f"method {m.name!r}: {exc}") from None
    if m.mask_checkpoint and not m.recast:
        raise ValueError(f"method {m.name!r}: a learned mask ranks re-cast pixels; add +recastF")
    try:
        object.__setattr__(m, "references", parse_references(m.references))
    except ValueError as exc:
        raise ValueError(f"method {m.name!r}: {exc}") from None
    try:
        parse_target(m.target_psnr, m.budget_ms)
    except ValueError as exc:
        raise ValueError(f"method {m.name!r}: {exc}") from None
    if m.references != 1 and (m.kind != "warp" or m.mask_checkpoint):
        raise ValueError(f"method {m.name!r}: several references go with warp methods and the analytic mask only")
    return m


def parse_method(spec, mask_checkpoint: str | None = None) -> Method:
    """A :class:`Method` from a spec string (module docstring) or a mapping of its fields; ``mask_checkpoint``
    is the learned mask that ``+learnedmask`` uses.

    >>> m = parse_method("warp:threshold+refine2")
    >>> m.name, m.heuristic, m.refine_steps, m.recast, m.references
    ('warp:threshold+refine2', 'threshold', 2, 0, 1)
    """
    if isinstance(spec, Mapping):
        d = dict(spec)
        unknown = set(d) - {"name", "heuristic", "refine_steps", "checkpoint", "model", "recast", "mask_checkpoint",
                            "references", "target_psnr", "budget_ms"}  # fmt: skip
        if unknown:
            raise ValueError(f"method {d}: unknown keys {sorted(unknown)}")
        if "name" not in d:
            raise ValueError(f"method {d}: a method given as a mapping needs a 'name'")
        d["refine_steps"] = int(d.get("refine_steps", 0))
        return _check_method(Method(**d))
    s = str(spec)
    kind, sep, rest = s.partition(":")
    if not sep or kind not in ("warp", "ckpt", "model", "plan") or not rest:
        raise ValueError(
            f"bad method {s!r}; expected warp:HEURISTIC[+refineN], ckpt:PATH[+HEURISTIC][+refineN], "
            "model:CLASS[+HEURISTIC] or plan:PdB|Tms[+HEURISTIC]"
        )
    if kind == "plan":
        return _parse_plan(s, rest)
    first, *mods = rest.split("+")
    heuristic, refine, recast = ("two_layer", 0, 0) if kind != "warp" else (first, 0, 0)
    learned, refs = None, 1
    for mod in mods:
        if mod.startswith("refine") and mod[6:].isdigit():
            refine = int(mod[6:])
        elif mod.startswith("recast") and kind == "warp":
            recast = parse_recast(mod[6:])
        elif mod.startswith("refs") and kind == "warp":
            try:
                refs = parse_references(mod[4:])
            except ValueError as exc:
                raise ValueError(f"method {s!r}: {exc}") from None
        elif mod == "learnedmask" and kind == "warp":
            if not mask_checkpoint:
                raise ValueError(f"method {s!r}: +learnedmask needs mask_checkpoint=PATH (a mask_head checkpoint)")
            learned = str(mask_checkpoint)
        elif mod in HEURISTICS and kind != "warp":
            heuristic = mod
        else:
            raise ValueError(
                f"method {s!r}: cannot read {mod!r} (expected refineN, recastF, refsN, learnedmask or a depth "
                "heuristic)"
            )
    if kind == "warp":
        return _check_method(Method(s, heuristic, refine, recast=recast, mask_checkpoint=learned, references=refs))
    if kind == "ckpt":
        name = "ckpt:" + "+".join([Path(first).stem, *mods])
        return _check_method(Method(name, heuristic, refine, checkpoint=first))
    name = "model:" + "+".join([first.rsplit(".", 1)[-1], *mods])
    return _check_method(Method(name, heuristic, refine, model=first))


def _parse_plan(s: str, rest: str) -> Method:
    """``plan:35dB[+HEURISTIC]`` or ``plan:300ms[+HEURISTIC]``."""
    first, *mods = rest.split("+")
    v = first.strip().lower()
    if v.endswith("db"):
        target = {"target_psnr": v[:-2]}
    elif v.endswith("ms"):
        target = {"budget_ms": v[:-2]}
    else:
        raise ValueError(f"method {s!r}: a plan is plan:PdB (a PSNR target) or plan:Tms (a time budget)")
    try:
        p, t = parse_target(**target)
    except ValueError as exc:
        raise ValueError(f"method {s!r}: {exc}") from None
    heuristic = "two_layer"
    for mod in mods:
        if mod not in HEURISTICS:
            raise ValueError(f"method {s!r}: cannot read {mod!r} (a plan takes a depth heuristic only)")
        heuristic = mod
    key = "target_psnr" if p == "psnr" else "budget_ms"
    return _check_method(Method(s, heuristic, **{key: t}))


def parse_methods(specs: Sequence, mask_checkpoint: str | None = None) -> list[Method]:
    """Parse a list of specs; repeated names get ``#2``, ``#3`` … appended (``run.json`` maps them to files)."""
    if not specs:
        raise ValueError("no methods to evaluate: set methods=[warp:two_layer, ...]")
    out, seen = [], {}
    for spec in specs:
        m = parse_method(spec, mask_checkpoint)
        n = seen.get(m.name, 0) + 1
        seen[m.name] = n
        if n > 1:
            m = dataclasses.replace(m, name=f"{m.name}#{n}")
        out.append(m)
    return out


def build_model(method: Method, grid: tuple[int, int], device: torch.device | str = "cpu") -> torch.nn.Module | None:
    """The method's network on ``device`` in eval mode (``None`` for warping alone).

    Raises:
        ValueError: when the network was built for another grid than the data set's.
        FileNotFoundError: for a missing checkpoint.
    """
    if method.kind in ("warp", "plan"):
        return None
    if method.kind == "ckpt":
        path = Path(method.checkpoint).expanduser()
        if not path.is_file():
            raise FileNotFoundError(f"method {method.name!r}: checkpoint {path} does not exist")
        from lfnet.learn.models import load_network

        net = load_network(str(path), map_location=device)
    else:
        import hydra.utils

        node = method.model
        if isinstance(node, str):
            net = hydra.utils.get_class(node)(grid=tuple(grid))
        else:
            net = hydra.utils.instantiate({**dict(node), "grid": list(grid)})
    net_grid = tuple(int(g) for g in getattr(net, "grid", grid))
    if net_grid != tuple(grid):
        raise ValueError(
            f"method {method.name!r}: the network is for a {net_grid} grid; the data set has {tuple(grid)}"
        )
    return net.to(device).eval()


@torch.no_grad()
def predict(
    item: Mapping,
    methods: Sequence[Method],
    models: Mapping[str, torch.nn.Module | None],
    device: torch.device,
    scene=None,
) -> dict[str, dict[str, torch.Tensor]]:
    """Run every method on one data-set item.

    Args:
        item: a :class:`lfnet.dataset.reader.LightFieldDataset` item (uint8 light field, Z-buffers, camera).
        scene: ``(volume, tf, render_kwargs)`` of the item (``data_gen.scenes.dataset_scene``); needed by
            re-casting methods only.

    Raises:
        ValueError: a re-casting method without ``scene``.

    Returns:
        method name → ``{"out": [V, 3, H, W], "warped": [V, 3, H, W]}`` (floats in [0, 1], on ``device``).
        Warps are shared by methods with the same heuristic and refinement.
    """
    camera = item["camera"]
    target = item["lightfield"].to(device).float() / 255.0
    ref = target[camera.reference_view][None]
    warps: dict[tuple[str, int], tuple[torch.Tensor, torch.Tensor]] = {}
    out = {}
    for m in methods:
        if m.warp_key not in warps:
            zbuffer = item["depth"][m.heuristic].to(device)[None]
            warps[m.warp_key] = warp_reference(ref, zbuffer, camera, m.refine_steps)
        if m.references != 1 or m.planned:
            out[m.name] = _synthesise_from_scene(camera, m, scene)
            continue
        warped, disp = warps[m.warp_key]
        model = models.get(m.name)
        if model is None:
            pred = warped
        else:
            pred = apply_residual(warped, model(warped, disp))
        if m.recast:
            front = item["depth"].get(FRONT_HEURISTIC)
            front = None if front is None else zbuffer_to_disparity(front.to(device), camera).to(torch.float32)
            pred = _recast(pred[0].clone(), ref[0], disp[0], camera, m, scene, warped[0], front)[None]
        out[m.name] = {"out": pred[0], "warped": warped[0]}
    return out


def _synthesise_from_scene(camera, m: Method, scene) -> dict[str, torch.Tensor]:
    if scene is None:
        raise ValueError(f"method {m.name!r} ray-casts from the scene: it needs the data set's scenes")
    volume, tf, kw = scene
    settings = SynthesisSettings(heuristic=m.heuristic, refine_steps=m.refine_steps, recast=m.recast,
                                 references=m.references, render=kw["settings"],
                                 render_backend=kw.get("backend", "auto"), target_psnr=m.target_psnr,
                                 budget_ms=m.budget_ms)  # fmt: skip
    res = synthesise(volume, tf, camera, settings=settings)
    return {"out": res.lightfield, "warped": res.warped, "check": res.check}


@functools.lru_cache(maxsize=4)
def mask_model(path: str):
    """The learned mask at ``path`` (:func:`lfnet.learn.mask.load_mask`), loaded once per process."""
    from lfnet.learn.mask import load_mask

    return load_mask(path)


def _recast(lightfield, reference, disparity, camera, m: Method, scene, warped, front) -> torch.Tensor:
    if scene is None:
        raise ValueError(f"method {m.name!r} re-casts pixels: it needs the data set's scenes (timing.scenes)")
    volume, tf, kw = scene
    recast = parse_recast(m.recast)
    if m.mask_checkpoint:
        score = mask_model(m.mask_checkpoint).score(warped, reference, disparity, front, camera.grid)
    else:
        terms = score_settings(None, ranking_only=recast != "auto")
        score = reliability_score(disparity, camera.grid, colour=reference, settings=terms, warped=warped)
    flat = select_pixels(score, recast, camera.reference_view)
    if flat.numel():
        backend = kw.get("backend", "auto") if lightfield.device.type == "cpu" else "auto"
        rays = render_rays(volume.to(lightfield.device), tf, camera, flat, settings=kw["settings"], backend=backend)
        write_pixels(lightfield, flat, rays.rgb)
    return lightfield
