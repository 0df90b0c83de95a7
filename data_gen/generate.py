"""``generate(cfg)``: render a light-field data set into resumable, distributable HDF5 shards.

For every family in ``cfg.families`` it writes ``{out}/{family}/`` — a data set in the format of DESIGN §4
(``manifest.json`` + ``{split}-{shard:05d}.h5``, see :mod:`data_gen.writer` and ``docs/datasets.md``).

- Deterministic: the content of sample ``i`` of split ``s`` depends only on ``(seed, family, s, i)`` and
  the config; shards are byte-identical across runs.
- Resumable: shards appear under their final name only when complete, and the manifest (updated atomically
  after each shard) records their checksums; a re-run of the same command skips finished shards.
- Distributable: process ``shard_index`` of ``num_shards`` writes every ``num_shards``-th shard and its own
  ``manifest.part-{k:05d}-of-{n:05d}.json``; ``merge=true`` validates the union and writes ``manifest.json``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from data_gen.sampling import Pools, SubjectCache, build_pools, make_tf, sample_spec, volume_files
from data_gen.writer import ShardWriter, write_json_atomic
from lfnet.dataset.reader import (
    FORMAT_VERSION,
    MANIFEST,
    SPLITS,
    check_coverage,
    config_diff,
    config_hash,
    shard_name,
)
from lfnet.images import quantise
from lfnet.lightfield import reference_index

__all__ = ["ShardPlan", "content_config", "generate", "plan_shards", "render_kwargs"]

#: config keys that decide the bytes of a family's data set (everything else only says how to run)
CONTENT_KEYS = ("seed", "shard_size", "camera", "render", "volumes", "writer")


@dataclass(frozen=True)
class ShardPlan:
    """One shard to write: samples ``start … start+count−1`` of ``split``."""

    split: str
    shard: int
    start: int
    count: int

    @property
    def name(self) -> str:
        return shard_name(self.split, self.shard)


def plan_shards(samples: Mapping[str, int], shard_size: int) -> list[ShardPlan]:
    """All shards of a family, split by split (``train`` first), in order.

    >>> [p.name for p in plan_shards({"train": 3, "unseen_tf": 1}, 2)]
    ['train-00000.h5', 'train-00001.h5', 'unseen_tf-00000.h5']
    """
    if shard_size < 1:
        raise ValueError(f"shard_size must be >= 1; got {shard_size}")
    unknown = set(samples) - set(SPLITS)
    if unknown:
        raise ValueError(f"unknown splits {sorted(unknown)} in samples; known: {', '.join(SPLITS)}")
    plans = []
    for split in SPLITS:
        n = int(samples.get(split, 0) or 0)
        if n < 0:
            raise ValueError(f"samples.{split} must be >= 0; got {n}")
        for k in range(math.ceil(n / shard_size)):
            plans.append(ShardPlan(split, k, k * shard_size, min(shard_size, n - k * shard_size)))
    return plans


def content_config(cfg: Mapping, family: str) -> dict:
    """The part of the config that decides a family's data (recorded in the manifest and every shard)."""
    if family not in cfg:
        raise ValueError(f"family {family!r} has no config section; add `{family}:` or pick from the config")
    out = {k: cfg[k] for k in CONTENT_KEYS}
    out["family"] = family
    out[family] = cfg[family]
    return out


def _plain(cfg) -> dict:
    if isinstance(cfg, DictConfig):
        cfg = OmegaConf.to_container(cfg, resolve=True)
    cfg = dict(cfg)
    cfg.pop("hydra", None)
    return cfg


def _manifest_name(shard_index: int, num_shards: int) -> str:
    return MANIFEST if num_shards == 1 else f"manifest.part-{shard_index:05d}-of-{num_shards:05d}.json"


def _load_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc}); delete it to regenerate") from exc


def _check_same_config(path: Path, manifest: Mapping, ccfg: Mapping) -> None:
    if config_hash(manifest.get("config", {})) != config_hash(ccfg):
        diff = config_diff(ccfg, manifest.get("config", {}))
        raise ValueError(
            f"{path} was written with a different config: {'; '.join(diff[:4])} (now != there); "
            "use another out= or the same config"
        )


def render_kwargs(render_cfg: Mapping) -> dict:
    """``render()`` keyword arguments: :class:`RenderSettings` from the ``render`` group (shared with
    ``lfnet-synth``) plus ``settings`` overrides, the backend and the device."""
    from lfnet.config.scene import build_settings

    extra = {k: tuple(v) if isinstance(v, list) else v for k, v in (render_cfg.get("settings") or {}).items()}
    settings = build_settings(render_cfg)
    if extra:
        settings = dataclasses.replace(settings, **extra)
    return {
        "settings": settings,
        "backend": render_cfg.get("backend", "auto"),
        "device": render_cfg.get("device") or "cpu",
    }


@dataclass
class _Job:
    """What writing the shards of one family needs."""

    cfg: dict
    family: str
    root: Path
    ccfg: dict
    pools: Pools
    subjects: SubjectCache
    render_kw: dict
    tfs: dict = dataclasses.field(default_factory=dict)
    stats: dict = dataclasses.field(default_factory=lambda: {"samples": 0, "render_s": 0.0, "write_s": 0.0})

    def write_shard(self, plan: ShardPlan, bar) -> dict:
        """Render and write one shard; returns its manifest entry."""
        from lfnet.render import render

        cfg, cam = self.cfg, self.cfg["camera"]
        hs = tuple(cfg["render"]["heuristics"])
        specs = [sample_spec(cfg["seed"], self.family, plan.split, i, self.pools, cam)
                 for i in range(plan.start, plan.start + plan.count)]  # fmt: skip
        order = sorted(range(plan.count), key=lambda j: (specs[j].volume_id, specs[j].tf_id, j))  # cache-friendly
        attrs = {"family": self.family, "split": plan.split, "shard": plan.shard, "start": plan.start,
                 "config": json.dumps(self.ccfg, sort_keys=True), "config_hash": config_hash(self.ccfg)}  # fmt: skip
        writer = ShardWriter(self.root / plan.name, plan.count, (cam["rows"], cam["cols"]), cam["height"],
                             cam["width"], hs, attrs, cfg["writer"]["compression"], cfg["writer"]["level"])  # fmt: skip
        with writer:
            for j in order:
                s = specs[j]
                vol = self.subjects.get(s.volume_id)
                tf = self.tfs.setdefault(s.tf_id, make_tf(s.tf_id))
                t0 = time.perf_counter()
                res = render(vol, tf, s.camera, views="all", heuristics=hs, **self.render_kw)
                t1 = time.perf_counter()
                depth = {h: res.depth[h][s.camera.reference_view].cpu().numpy() for h in hs}
                writer.write(j, quantise(res.rgb), depth, s.camera, s.volume_id, s.tf_id, s.index)
                self.stats["render_s"] += t1 - t0
                self.stats["write_s"] += time.perf_counter() - t1
                self.stats["samples"] += 1
                bar.update(1)
            t2 = time.perf_counter()
            info = writer.commit(plan.split, plan.shard, plan.start)
            self.stats["write_s"] += time.perf_counter() - t2
        return info.to_dict()


def _skeleton(cfg: Mapping, family: str, ccfg: Mapping, pools, plans) -> dict:
    cam = cfg["camera"]
    splits = {}
    for p in plans:
        s = splits.setdefault(p.split, {"n_samples": 0, "n_shards": 0, "shard_size": int(cfg["shard_size"])})
        s["n_samples"] += p.count
        s["n_shards"] += 1
    tf_ids = sorted({t for ids in pools.tfs.values() for t in ids})
    return {
        "format_version": FORMAT_VERSION,
        "family": family,
        "preset": cfg.get("preset"),
        "config": ccfg,
        "config_hash": config_hash(ccfg),
        "grid": [int(cam["rows"]), int(cam["cols"])],
        "reference_index": list(reference_index((int(cam["rows"]), int(cam["cols"])))),
        "image_size": [int(cam["height"]), int(cam["width"])],
        "heuristics": list(cfg["render"]["heuristics"]),
        "splits": splits,
        "pools": pools.to_dict(),
        "tfs": {t: make_tf(t).to_dict() for t in tf_ids},
        "shards": {},
        "complete": False,
        "stats": {"samples": 0, "render_s": 0.0, "write_s": 0.0, "volume_s": 0.0, "wall_s": 0.0},
    }


def _prepare_family(cfg: Mapping, family: str, out: Path):
    ccfg = content_config(cfg, family)
    fam = cfg[family]
    plans = plan_shards(fam.get("samples") or {}, int(cfg["shard_size"]))
    if not plans:
        raise ValueError(f"{family}.samples asks for no samples at all")
    vdir = cfg["volumes"].get("dir")
    files = [p.name for p in volume_files(vdir, cfg["volumes"].get("pattern") or "*")] if vdir else None
    unseen = float(cfg["volumes"].get("unseen_fraction", 0.2))
    pools = build_pools(family, fam, cfg["seed"], files, unseen, splits=sorted({p.split for p in plans}))
    return ccfg, plans, pools


def _generate_family(cfg: Mapping, family: str, out: Path, bar_factory) -> dict:
    k, n = int(cfg["shard_index"]), int(cfg["num_shards"])
    ccfg, plans, pools = _prepare_family(cfg, family, out)
    root = out / family
    root.mkdir(parents=True, exist_ok=True)
    for other in [root / MANIFEST, *sorted(root.glob("manifest.part-*.json"))]:
        if other.is_file():
            _check_same_config(other, _load_json(other), ccfg)
    mpath = root / _manifest_name(k, n)
    for stale in root.glob(f".{mpath.name}.tmp-*"):
        stale.unlink(missing_ok=True)
    manifest = _skeleton(cfg, family, ccfg, pools, plans)
    if mpath.is_file():
        old = _load_json(mpath)
        manifest["shards"], manifest["stats"] = old.get("shards", {}), old.get("stats", manifest["stats"])
    if n > 1:
        manifest["part"] = {"shard_index": k, "num_shards": n}
    mine = [p for g, p in enumerate(plans) if g % n == k]
    done = set()
    for p in mine:
        for stale in root.glob(f".{p.name}.tmp-*"):  # left behind by a killed run
            stale.unlink(missing_ok=True)
        e, f = manifest["shards"].get(p.name), root / p.name
        if e and f.is_file() and f.stat().st_size == e["bytes"] and (e["start"], e["count"]) == (p.start, p.count):
            done.add(p.name)
        else:
            manifest["shards"].pop(p.name, None)
    todo = [p for p in mine if p.name not in done]
    write_json_atomic(mpath, manifest)  # from the start, the folder says what it is and that it is incomplete
    subjects = SubjectCache(cfg[family], cfg["volumes"], cfg["render"].get("device"), cfg.get("volume_cache", 32))
    job = _Job(cfg, family, root, ccfg, pools, subjects, render_kwargs(cfg["render"]))
    stats = job.stats
    t_start = time.perf_counter()
    total = sum(p.count for p in mine)
    with bar_factory(total=total, initial=total - sum(p.count for p in todo), desc=family) as bar:
        for p in todo:
            bar.set_postfix_str(p.name, refresh=False)
            entry = job.write_shard(p, bar)
            t0 = time.perf_counter()
            manifest["shards"][p.name] = entry
            write_json_atomic(mpath, manifest)
            stats["write_s"] += time.perf_counter() - t0
            if cfg.get("pause_after_shard_s"):
                time.sleep(float(cfg["pause_after_shard_s"]))
    wall = time.perf_counter() - t_start
    run_stats = {**stats, "volume_s": subjects.seconds, "wall_s": wall}
    for key, v in run_stats.items():
        manifest["stats"][key] = manifest["stats"].get(key, 0) + v
    if n == 1:
        check_coverage(manifest, str(mpath))
        manifest["complete"] = True
    write_json_atomic(mpath, manifest)
    return {**run_stats, **_rates(run_stats), "shards_written": len(todo), "shards_skipped": len(done),
            "root": str(root), "manifest": str(mpath)}  # fmt: skip


def _rates(s: Mapping) -> dict:
    n = max(int(s["samples"]), 1)
    return {
        "render_ms_per_lf": 1e3 * s["render_s"] / n,
        "write_ms_per_lf": 1e3 * s["write_s"] / n,
        "volume_ms_per_lf": 1e3 * s["volume_s"] / n,
        "lf_per_min": 60.0 * s["samples"] / s["wall_s"] if s["wall_s"] > 0 and s["samples"] else 0.0,
        "write_fraction": s["write_s"] / s["wall_s"] if s["wall_s"] > 0 else 0.0,
    }


def merge(cfg: Mapping, out: Path) -> list[Path]:
    """Validate the union of a sharded run's parts (config, coverage, sizes, checksums) and write each
    family's ``manifest.json``.

    Raises:
        FileNotFoundError: when a family has no manifest part.
        ValueError: for parts with different configs, conflicting or missing shards, or a corrupt shard.
    """
    from lfnet.dataset.reader import read_manifest, verify_shard

    roots = []
    for family in cfg["families"]:
        ccfg, plans, pools = _prepare_family(cfg, family, out)
        root = out / family
        parts = sorted(root.glob("manifest.part-*.json"))
        if (root / MANIFEST).is_file():
            parts.append(root / MANIFEST)
        if not parts:
            raise FileNotFoundError(f"nothing to merge in {root}: no manifest.part-*.json")
        manifest = _skeleton(cfg, family, ccfg, pools, plans)
        stats = manifest["stats"]
        for path in parts:
            part = _load_json(path)
            _check_same_config(path, part, ccfg)
            for name, entry in part.get("shards", {}).items():
                prev = manifest["shards"].get(name)
                if prev is not None and prev["sha256"] != entry["sha256"]:
                    raise ValueError(f"shard {root / name}: two parts record different checksums for it")
                manifest["shards"][name] = entry
            if path.name != MANIFEST:
                for key in stats:
                    stats[key] += part.get("stats", {}).get(key, 0)
        check_coverage(manifest, str(root))
        for name in sorted(manifest["shards"]):
            verify_shard(root, manifest, name)
        manifest["complete"] = True
        write_json_atomic(root / MANIFEST, manifest)
        read_manifest(root)
        print(f"merged {len(parts)} part(s), {len(manifest['shards'])} shards: {root / MANIFEST}")
        roots.append(root)
    return roots


def generate(cfg: DictConfig | Mapping) -> Path:
    """Generate (or resume, merge, or summarise) the data sets described by ``cfg`` (``conf/generate.yaml``).

    Returns:
        The output folder (one sub-folder per family).

    Raises:
        ValueError: for bad settings or an ``out`` folder written with another config.
        FileNotFoundError: for a missing ``volumes.dir`` or, with ``info``/``merge``, a missing data set.
    """
    from tqdm.auto import tqdm

    cfg = _plain(cfg)
    out = Path(cfg.get("out") or Path.cwd()).expanduser().resolve()
    k, n = int(cfg["shard_index"]), int(cfg["num_shards"])
    if n < 1 or not 0 <= k < n:
        raise ValueError(f"need 0 <= shard_index < num_shards; got shard_index={k}, num_shards={n}")
    unknown = [f for f in cfg["families"] if f not in cfg]
    if unknown:
        raise ValueError(f"families {unknown} have no config section")
    root = (cfg.get("data") or {}).get("root")
    if cfg.get("merge"):
        merge(cfg, out)
    elif not (cfg.get("info") and root):
        out.mkdir(parents=True, exist_ok=True)

        def bar(**kw):
            return tqdm(unit="LF", disable=not cfg.get("progress", True), dynamic_ncols=True, **kw)

        report = {f: _generate_family(cfg, f, out, bar) for f in cfg["families"]}
        stats_path = out / ("generation_stats.json" if n == 1 else f"generation_stats.part-{k:05d}-of-{n:05d}.json")
        # a re-run that finds every shard already written keeps the statistics of the run that wrote them
        previous = json.loads(stats_path.read_text()) if stats_path.is_file() else {}
        kept = {f: previous[f] if r["shards_written"] == 0 and f in previous else r for f, r in report.items()}
        write_json_atomic(stats_path, kept)
        for f, r in report.items():
            state = "complete" if n == 1 else f"part {k + 1} of {n} (run merge=true when all are done)"
            print(
                f"{f}: {r['shards_written']} shards written, {r['shards_skipped']} already there, {state}; "
                f"{r['lf_per_min']:.1f} LF/min (render {r['render_ms_per_lf']:.0f} ms, write "
                f"{r['write_ms_per_lf']:.0f} ms per LF) -> {r['root']}"
            )
    if cfg.get("info"):
        from lfnet.dataset.info import info

        info(Path(root).expanduser() if root else out, out, int((cfg.get("preview") or {}).get("samples", 4)))
    print(f"wrote {out}")
    return out
