"""The speed/accuracy trade: wall time and PSNR/SSIM of synthesis configurations against the exact light field.

Every point varies what users trade — samples per ray (the step), the early-termination threshold, empty-space
skipping, the depth heuristic, warp refinement, the CNN size, the sampling dtype, the image size — one at a time
around a base configuration (``axes``), plus any ``extra`` combinations, plus ray-casting every view (``raycast``,
the alternative to synthesis). Each synthesis point is timed by the pipeline's stage timer
(:mod:`lfnet.synthesis.timing`: the median stage total of at least ``repeats`` calls after a warm-up, more for
fast points until they add up to ``min_time_s``) and scored against
the *exact* light field of each scene: every view ray-cast with ``exact`` settings (fine step, no early
termination) at the point's image size. Scores exclude the reference view (DESIGN §4) and are means over scenes.
Points at another image size than the base are scored against the exact light field at *their* size, so they are
left out of the Pareto front and the recommendation (``comparable`` false).

ST-LPIPS (alex, :class:`lfnet.metrics.StLpipsMetric`; ``st_lpips: true`` in the config) is scored with the
network built once and the exact light field's features computed once per scene and size; it needs views of at
least 21² pixels (:data:`lfnet.metrics.STLPIPS_MIN_SIZE`): smaller points get ``None`` and the reason in
``st_lpips_note``, as do all points when the metric is unavailable or off (``sweep.json``'s ``st_lpips`` says why).

Honesty: a CNN point without a checkpoint is an *untrained* network, so only its time is meaningful; its PSNR and
SSIM are reported as n/a (``None``). CNN points are timed on the first scene only (a CNN's cost does not depend on
the content).

The planner (``planner: {budgets_ms: [...], targets_db: [...]}``) adds its picks as points of family ``plan``,
marked on the figure; every synthesis point carries its predicted PSNR (``predicted_psnr``) and its check
(``check_psnr`` with its 95 % interval ``check_low``–``check_high``, drawn as a bar on the figure;
:mod:`lfnet.synthesis.check`) beside the measured one.

The Pareto front: points not dominated in (lower time, higher PSNR). The recommended default: among the synthesis
points, the fastest one within ``rule_db`` dB of the best synthesis PSNR (the rule is written into the output). The
points, the front and the recommendation are :mod:`lfnet.evaluation.sweep_points`; this module measures them.
"""

from __future__ import annotations

import functools
import statistics
import time
from collections.abc import Mapping
from pathlib import Path

import torch

from lfnet.config.scene import build_camera, build_layering, build_tf, build_volume

# the points and the choice among them live in sweep_points (issue #39); their names here stay importable
from lfnet.evaluation.sweep_points import AXES, expand_points, pareto_front, recommend
from lfnet.jsonio import write_json
from lfnet.metrics import STLPIPS_MIN_SIZE, StLpipsMetric, lightfield_scores, summarise
from lfnet.render import RenderSettings, render, render_rays
from lfnet.synthesis.pipeline import synthesise
from lfnet.synthesis.recast import oracle_pixels, write_pixels
from lfnet.synthesis.timing import median_stages, with_total

__all__ = ["expand_points", "pareto_front", "recommend", "run_sweep", "sweep_table"]


def _settings(p: Mapping, unit: float) -> RenderSettings:
    return RenderSettings(
        step=float(p["step_voxels"]) * unit,
        early_termination=p["early_termination"],
        empty_space_skipping=bool(p["empty_space_skipping"]),
        dtype=str(p["dtype"]),
    )


def _repeats(first_ms: float, repeats: int, min_time_s: float, cap: int = 50) -> int:
    """At least ``repeats`` calls, more for fast calls so the timed calls add up to ``min_time_s``.

    >>> _repeats(10.0, 3, 0.5), _repeats(1000.0, 3, 0.5)
    (50, 3)
    """
    return max(1, int(repeats), min(cap, int(1e3 * min_time_s / max(first_ms, 1e-6)) + 1))


def _time_call(fn, repeats: int, min_time_s: float = 0.0) -> tuple[float, int, list, object]:
    """Median wall ms of ``fn()`` after a warm-up call, the number of timed calls, the results' stage timings
    (``res.timings`` where present) and the last result."""
    t0 = time.perf_counter()
    res = fn()
    n = _repeats(1e3 * (time.perf_counter() - t0), repeats, min_time_s)
    walls, stages = [], []
    for _ in range(n):
        t0 = time.perf_counter()
        res = fn()
        walls.append(1e3 * (time.perf_counter() - t0))
        stages.append(getattr(res, "timings", {}))
    return statistics.median(walls), n, stages, res


def _mean(xs):
    xs = [x for x in xs if x is not None]
    return sum(xs) / len(xs) if xs else None


def _load_scenes(cfg: Mapping, device: torch.device) -> list[dict]:
    cam_cfg = dict(cfg.get("camera") or {})
    scenes = []
    for s in cfg["scenes"]:
        vol = build_volume(s["volume"]).to(device)
        scenes.append({"name": s["name"], "volume": vol, "tf": build_tf(s.get("tf") or {}, vol),
                       "camera": {**cam_cfg, **dict(s.get("camera") or {})}})  # fmt: skip
    return scenes


class _Models:
    """The CNN of each point, built once: ``(network, trained)`` from a checkpoint, or untrained from a node."""

    def __init__(self, cfg: Mapping, device: torch.device) -> None:
        cam_cfg = dict(cfg.get("camera") or {})
        self.grid = (int(cam_cfg.get("rows", 8)), int(cam_cfg.get("cols", 8)))
        self.ckpts, self.nodes = dict(cfg.get("checkpoints") or {}), dict(cfg.get("cnns") or {})
        self.device, self.cache = device, {}

    def get(self, cnn: str) -> tuple[torch.nn.Module | None, bool]:
        if cnn == "none":
            return None, False
        if cnn not in self.cache:
            if cnn in self.ckpts:
                from lfnet.learn.models import load_network

                self.cache[cnn] = (load_network(str(self.ckpts[cnn]), map_location=self.device).eval(), True)
            else:
                import hydra.utils

                node = self.nodes.get(cnn)
                if node is None:
                    raise ValueError(f"unknown CNN size {cnn!r}; define it under sweep.cnns or sweep.checkpoints")
                net = hydra.utils.instantiate({**dict(node), "grid": list(self.grid)}).to(self.device).eval()
                self.cache[cnn] = (net, False)
        return self.cache[cnn]


def _measure(p: Mapping, sc: Mapping, cam, model, timing: Mapping, device, truth) -> tuple[dict, torch.Tensor]:
    """Time one point on one scene; returns its row (time, timed calls, stages) and the light field.

    ``truth()`` gives the exact light field (the oracle family ranks pixels by their true error). A synthesis
    point's ``time_ms`` is the median of its stage total (:mod:`lfnet.synthesis.timing`, the one
    definition every command uses); ``wall_ms`` is the median wall time of the whole call, which also holds the
    colour-only cast that measures ``depth_heuristic``. A ray-cast point's time is the wall time of the cast.
    """
    st = _settings(p, sc["volume"].unit_distance)
    if p["family"] == "raycast":
        fn = functools.partial(render, sc["volume"], sc["tf"], cam, views="all", heuristics=(), settings=st,
                               device=device)  # fmt: skip
        wall, n_timed, _, res = _time_call(fn, timing["raycast_repeats"])
        return {"time_ms": wall, "wall_ms": wall, "timed_calls": n_timed, "stages_ms": {"full_render": wall}}, res.rgb
    backend = str(p.get("backend") or "auto")
    recast = 0 if p["family"] == "oracle" else p.get("recast", 0)
    fn = functools.partial(synthesise, sc["volume"], sc["tf"], cam, p["heuristic"], model, settings=st,
                           refine_steps=int(p["refine_steps"]), device=device, render_backend=backend,
                           recast=recast, layers=int(p.get("layers", 1)), layering=timing.get("layering"),
                           references=p.get("references", 1), target_psnr=p.get("target_psnr"),
                           budget_ms=p.get("budget_ms"))  # fmt: skip
    with torch.no_grad():
        reps, min_time = (timing["cnn_repeats"], 0.0) if model is not None else (timing["repeats"], timing["min_time"])
        wall, n_timed, st_list, res = _time_call(fn, reps, min_time)
    stages = median_stages(st_list)
    lf = res.lightfield
    if p["family"] == "oracle":  # the warp, then the truly worst pixels ray-cast exactly (timed like recast)
        flat = oracle_pixels(lf, truth().to(lf.device), float(p["recast"]), cam.reference_view)
        cast = functools.partial(render_rays, sc["volume"], sc["tf"], cam, flat, settings=st, backend=backend,
                                 device=device)  # fmt: skip
        ms, _, _, rays = _time_call(cast, timing["repeats"], timing["min_time"])
        lf = write_pixels(lf.clone(), flat, rays.rgb)
        stages = with_total({**stages, "recast": ms})
    row = {"time_ms": stages["total"], "wall_ms": wall, "timed_calls": n_timed, "stages_ms": stages,
           "recast_fraction": res.recast_fraction if p["family"] != "oracle" else float(p["recast"])}  # fmt: skip
    if res.predicted is not None:
        row["predicted_psnr"] = res.predicted.psnr
    if res.check is not None and p["family"] != "oracle":  # the check: sampled exact rays, a 95 % interval
        c = res.check
        row |= {"check_psnr": c.psnr, "check_low": c.low, "check_high": c.high, "check_rays": c.rays,
                "check_ms": c.ms}  # fmt: skip
    if res.plan is not None:  # what the planner chose, and why
        row["plan"] = {k: res.plan[k] for k in ("chosen", "why", "warnings")}
    return row, lf


class _StLpips:
    """ST-LPIPS of a point's light field against the exact one: the metric built once, the exact light field's
    features cached per scene and size; ``None`` and a reason when it cannot be scored."""

    def __init__(self, enabled: bool, device: torch.device) -> None:
        self.metric = StLpipsMetric.create(device) if enabled else StLpipsMetric(None, "disabled (st_lpips=false)")
        self.features: dict = {}

    def __call__(self, key, lf: torch.Tensor, truth: torch.Tensor, ref_view: int) -> tuple[float | None, str]:
        if not self.metric.available:
            return None, f"ST-LPIPS unavailable: {self.metric.reason}"
        if min(lf.shape[-2:]) < STLPIPS_MIN_SIZE:
            return (
                None,
                f"ST-LPIPS needs views of at least {STLPIPS_MIN_SIZE}² px; these are {lf.shape[-2]}×{lf.shape[-1]}",
            )
        if key not in self.features:
            self.features[key] = self.metric.reference(truth)
        per_view = self.metric(lf, b_features=self.features[key])
        s = summarise(per_view, exclude=ref_view)
        return (s.mean, "") if s.n else (None, f"ST-LPIPS undefined: {s.reason}")


def run_sweep(cfg: Mapping, out: str | Path | None = None, device: str | torch.device | None = None, log=print) -> dict:
    """Run the sweep described by ``cfg`` (``conf/speed_accuracy/default.yaml``) and write ``sweep.json``, ``sweep.csv``
    and ``figures/speed_accuracy.png`` to ``out``.

    Returns:
        The content of ``sweep.json``.
    """
    from lfnet.evaluation.outputs import write_csv
    from lfnet.evaluation.provenance import run_info
    from lfnet.evaluation.sweep_figure import speed_accuracy_plot

    out = Path(str(out if out is not None else cfg["out"])).expanduser()
    out.mkdir(parents=True, exist_ok=True)
    device = torch.device(str(device or cfg.get("device") or "cpu"))
    points = expand_points(cfg)
    timing = {
        "repeats": int(cfg.get("repeats", 5)),
        "cnn_repeats": int(cfg.get("cnn_repeats", 1)),
        "raycast_repeats": int(cfg.get("raycast_repeats", 1)),
        "min_time": float(cfg.get("min_time_s", 0.0)),
        "layering": build_layering(cfg.get("layering")),
    }
    t_start = time.perf_counter()
    scenes = _load_scenes(cfg, device)
    exact_cfg = {**points[0], **dict(cfg.get("exact") or {})}
    exact: dict = {}

    def camera(k: int, p: Mapping):
        cam = scenes[k]["camera"]
        baseline = float(cam.get("baseline", 0.006)) * float(p.get("baseline", 1.0))
        return build_camera({**cam, "width": int(p["size"]), "height": int(p["size"]), "baseline": baseline})

    def truth(k: int, p: Mapping) -> torch.Tensor:
        key = (k, int(p["size"]), float(p.get("baseline", 1.0)))
        if key not in exact:
            sc = scenes[k]
            log(f"  exact light field: {sc['name']} at {key[1]}², baseline {key[2]:g}× ...")
            st = _settings(exact_cfg, sc["volume"].unit_distance)
            exact[key] = render(
                sc["volume"], sc["tf"], camera(k, p), views="all", heuristics=(), settings=st, device=device
            ).rgb.cpu()
        return exact[key]

    models = _Models(cfg, device)
    st_lpips = _StLpips(bool(cfg.get("st_lpips", True)), device)
    for n, p in enumerate(points):
        log(f"[{n + 1}/{len(points)}] {p['label']}")
        model, trained = models.get(p.get("cnn") or "none")
        per_scene = []
        for k, sc in enumerate(scenes):
            if model is not None and not trained and k > 0:
                break  # an untrained CNN: time only, on the first scene
            cam = camera(k, p)
            row, lf = _measure(p, sc, cam, model, timing, device, functools.partial(truth, k, p))
            row = {"scene": sc["name"], **row, "psnr": None, "ssim": None, "st_lpips": None}
            if model is None or trained:
                s = lightfield_scores(lf.cpu(), truth(k, p), cam.reference_view)
                row.update(psnr=s["psnr"]["mean"], ssim=s["ssim"]["mean"])
                row["st_lpips"], row["st_lpips_note"] = st_lpips(
                    (k, int(p["size"]), float(p.get("baseline", 1.0))), lf.cpu(), truth(k, p), cam.reference_view
                )
            per_scene.append(row)
        p["scenes"] = per_scene
        p["time_ms"] = _mean([r["time_ms"] for r in per_scene])
        p["psnr"], p["ssim"] = _mean([r["psnr"] for r in per_scene]), _mean([r["ssim"] for r in per_scene])
        p["st_lpips"] = _mean([r["st_lpips"] for r in per_scene])
        p["predicted_psnr"] = _mean([r.get("predicted_psnr") for r in per_scene])
        for key in ("check_psnr", "check_low", "check_high", "check_ms"):
            p[key] = _mean([r.get(key) for r in per_scene])
        if per_scene and "plan" in per_scene[0]:  # the first scene's choice (every scene's is in its row)
            p["plan"] = per_scene[0]["plan"]
        p["st_lpips_note"] = next((r["st_lpips_note"] for r in per_scene if r.get("st_lpips_note")), "")
        p["note"] = (
            "untrained CNN: time only, PSNR n/a"
            if model is not None and not trained
            else (
                ""
                if p["comparable"]
                else f"scored against the exact light field at {p['size']}², baseline "
                f"{float(p['baseline']):g}×: not comparable"
            )
        )
        psnr = "n/a" if p["psnr"] is None else f"{p['psnr']:.2f} dB"
        log(f"    {p['time_ms']:.1f} ms, PSNR {psnr}")
    front = pareto_front(points)
    for i, p in enumerate(points):
        p["pareto"] = i in front
    rec = recommend(points, float(cfg.get("rule_db", 0.5)))
    for i, p in enumerate(points):
        p["recommended"] = i == rec.get("index")
    result = {
        "command": "lfnet-eval sweep",
        **{"environment": run_info(device)},
        "points": points,
        "pareto_front": front,
        "recommendation": rec,
        "wall_s": time.perf_counter() - t_start,
        "scenes": [
            {
                "name": s["name"],
                "volume": s["volume"].name,
                "shape": list(s["volume"].shape),
                "tf": s["tf"].name,
                "camera": s["camera"],
            }
            for s in scenes
        ],
        "st_lpips": {"available": st_lpips.metric.available, "reason": st_lpips.metric.reason},
        "exact": {k: exact_cfg[k] for k in ("step_voxels", "early_termination", "empty_space_skipping", "dtype")},
        "repeats": timing["repeats"],
        "cnn_repeats": timing["cnn_repeats"],
        "raycast_repeats": timing["raycast_repeats"],
        "min_time_s": timing["min_time"],
        "config": _plain(cfg),
    }
    write_json(out / "sweep.json", result, default=str)
    cols = ["label", "family", "axis", *AXES, "time_ms", "psnr", "ssim", "st_lpips", "comparable", "pareto",
            "recommended", "note", "st_lpips_note"]  # fmt: skip
    write_csv(out / "sweep.csv", points, cols)
    speed_accuracy_plot(result, out / "figures" / "speed_accuracy.png")
    log(sweep_table(result))
    log(f"recommended default ({rec['rule']}): {rec.get('label')}")
    log(f"sweep took {result['wall_s']:.0f} s; wrote {out}")
    return result


def _plain(cfg):
    try:
        from omegaconf import OmegaConf

        return OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(cfg)
    except ImportError:  # pragma: no cover
        return dict(cfg)


def sweep_table(result: Mapping) -> str:
    """A markdown table of the sweep's points (time, PSNR, SSIM, ST-LPIPS, Pareto, recommended)."""
    lines = [
        "| configuration | family | time (ms) | PSNR (dB) | SSIM | ST-LPIPS | Pareto | note |",
        "|---|---|---:|---:|---:|---:|:-:|---|",
    ]
    for p in sorted(result["points"], key=lambda p: p["time_ms"]):
        psnr = "n/a" if p["psnr"] is None else f"{p['psnr']:.2f}"
        ssim = "n/a" if p["ssim"] is None else f"{p['ssim']:.4f}"
        stl = "n/a" if p.get("st_lpips") is None else f"{p['st_lpips']:.4f}"
        star = " **(recommended)**" if p.get("recommended") else ""
        lines.append(
            f"| {p['label']}{star} | {p['family']} | {p['time_ms']:.1f} | {psnr} | {ssim} | {stl} | "
            f"{'●' if p.get('pareto') else ''} | {p.get('note', '')} |"
        )
    return "\n".join(lines)
