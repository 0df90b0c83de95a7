"""The report's analysis tables: does each network beat its warp, and what its residual looks like.

Runs of one network that differ only by their seed are named with a ``_s<seed>`` suffix on the checkpoint's stem
(``ckpt:ours_s0``, ``ckpt:ours_s1``, …; see ``docs/training.md``). :func:`seed_groups` finds them, and the verdict
table shows each group as one row: the mean over seeds ± their spread, the sample standard deviation over seeds.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence

__all__ = ["residual_blocks", "seed_groups", "seed_spread", "verdict_blocks"]

#: ``<stem>_s<seed>[+modifiers]``: the stem has no ``+`` (method modifiers come after the checkpoint's stem)
_SEED_NAME = re.compile(r"^(?P<stem>[^+]+)_s(?P<seed>\d+)(?P<rest>(?:\+.*)?)$")


def seed_groups(names: Sequence[str], diff_to: Mapping[str, str] | None = None) -> dict[str, list[str]]:
    """Methods whose names differ only by a seed suffix ``_s<N>``, grouped under one label.

    Only groups of two or more are returned. With ``diff_to`` (network → the warp it corrects), methods are
    grouped only when they correct the same warp.

    Args:
        names: method names, in the order the members are listed.
        diff_to: optional network → warp-only method map.

    Returns:
        label → member names; the label replaces the seed by the set of seeds, e.g. ``ckpt:ours_s{0,1,2}``.

    >>> seed_groups(["warp:two_layer", "ckpt:ours_s0", "ckpt:ours_s1", "ckpt:ours_s0+refine2", "ckpt:x_s2"])
    {'ckpt:ours_s{0,1}': ['ckpt:ours_s0', 'ckpt:ours_s1']}
    """
    found: dict[tuple, list[tuple[int, str]]] = {}
    for name in names:
        m = _SEED_NAME.match(name)
        if m:
            key = (m["stem"], m["rest"], (diff_to or {}).get(name))
            found.setdefault(key, []).append((int(m["seed"]), name))
    groups = {}
    for (stem, rest, _), members in found.items():
        if len(members) > 1:
            seeds = ",".join(str(s) for s, _ in members)
            groups[f"{stem}_s{{{seeds}}}{rest}"] = [n for _, n in members]
    return groups


def seed_spread(values: Sequence[float]) -> tuple[float, float]:
    """Mean and spread (sample standard deviation, ``n − 1``) of one quantity over seeds; spread NaN for one.

    >>> seed_spread([1.0, 2.0, 3.0])
    (2.0, 1.0)
    """
    v = [float(x) for x in values]
    if not v:
        return math.nan, math.nan
    mean = sum(v) / len(v)
    if len(v) < 2:
        return mean, math.nan
    return mean, math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1))


def _num(x: float, fmt: str, unit: str = "") -> str:
    """A number for a table cell; ``n/a`` where it is undefined (never ``nan`` in the report)."""
    return "n/a" if x is None or not math.isfinite(x) else f"{format(x, fmt)}{unit}"


def _change(split, net, base, metrics, by_key) -> tuple[float, float, float]:
    """Mean PSNR and SSIM change of ``net`` over ``base`` on one split, and the share of light fields improved."""
    pairs = [
        (float(r["psnr"]), float(by_key[(split, base, r["index"])]["psnr"]))
        for (sp, m, _), r in by_key.items()
        if sp == split and m == net and (split, base, r["index"]) in by_key
        and r["psnr"] not in ("", None) and by_key[(split, base, r["index"])]["psnr"] not in ("", None)
    ]  # fmt: skip

    def diff(key):  # an undefined mean (null, DESIGN §6) makes the change undefined: NaN here, "n/a" in the table
        a, b = metrics[split][net][key]["mean"], metrics[split][base][key]["mean"]
        return math.nan if a is None or b is None else a - b

    d_psnr, d_ssim = diff("psnr"), diff("ssim")
    better = sum(a > b for a, b in pairs) / len(pairs) if pairs else float("nan")
    return d_psnr, d_ssim, better


def _seed_verdict(d_psnr, d_ssim, better) -> str:
    """Real only when both mean changes exceed their spread over seeds and most light fields improve."""
    (mp, sp), (ms, ss), (mb, _) = seed_spread(d_psnr), seed_spread(d_ssim), seed_spread(better)
    if mp > sp and ms > ss and mb > 0.5:
        return "**yes**"
    if mp > 0 and ms > 0 and mb > 0.5:
        return "no (within the spread)"
    return "no"


def _group_rows(label, members, splits, metrics, by_key, diff_to) -> list[list[str]]:
    """One verdict row per split for the seeds ``members`` of one network: mean ± spread over seeds."""
    rows = []
    for s in splits:
        changes = [_change(s, n, diff_to[n], metrics, by_key) for n in members if n in metrics[s]]
        if not changes:
            continue
        d_psnr, d_ssim, better = (list(c) for c in zip(*changes, strict=True))
        (mp, sp), (ms, ss), (mb, sb) = seed_spread(d_psnr), seed_spread(d_ssim), seed_spread(better)
        rows.append([
            label, s, f"{_num(mp, '+.3f')} ± {_num(sp, '.3f')}", f"{_num(ms, '+.4f')} ± {_num(ss, '.4f')}",
            f"{_num(100 * mb, '.0f')} ± {_num(100 * sb, '.0f')} %",
            str(len(changes)), _seed_verdict(d_psnr, d_ssim, better),
        ])  # fmt: skip
    return rows


def verdict_blocks(splits, metrics, per_lf, diff_to) -> list[tuple]:
    """Does each network beat the warp it corrects? Mean differences and the share of light fields improved.

    Networks whose names differ only by a seed suffix (:func:`seed_groups`) make one row per split: each seed's
    change against the warp, then their mean ± spread over seeds; such a gain counts only when it exceeds the
    spread (PSNR and SSIM alike).

    Args:
        splits: the splits, in order.
        metrics: ``metrics.json`` (split → method → entry).
        per_lf: the rows of ``per_lightfield.csv``.
        diff_to: network method → the warp-only method it corrects.
    """
    title = ("h2", "Does the CNN beat warping alone?")
    if not diff_to:
        return [title, ("p", "No network method with a matching warp-only method was evaluated.")]
    by_key = {(r["split"], r["method"], r["index"]): r for r in per_lf}
    groups = seed_groups(list(diff_to), diff_to)
    first_of = {members[0]: label for label, members in groups.items()}
    grouped = {n for members in groups.values() for n in members}
    rows = []
    for net, base in diff_to.items():
        if net in first_of:
            rows += _group_rows(first_of[net], groups[first_of[net]], splits, metrics, by_key, diff_to)
        if net in grouped:
            continue
        for s in splits:
            d_psnr, d_ssim, better = _change(s, net, base, metrics, by_key)
            verdict = "**yes**" if d_psnr > 0 and d_ssim > 0 and better > 0.5 else "no"
            rows.append([net, s, _num(d_psnr, "+.3f"), _num(d_ssim, "+.4f"), _num(100 * better, ".0f", " %"), "1",
                         verdict])  # fmt: skip
    return [
        title,
        (
            "p",
            "Each network against the warp it corrects (same heuristic and refinement), on the same light fields: "
            "the change of the mean PSNR (dB) and SSIM, and the share of light fields whose PSNR improves. A "
            "network counts as beating warping alone when both means rise and more than half the light fields "
            "improve. Runs that differ only by their seed (names ending in _s<seed>) make one row: the mean over "
            "seeds ± the sample standard deviation over seeds, and their gain counts only when both mean "
            "changes exceed that spread; a single run has no spread to compare with.",
        ),
        ("table", ["network", "split", "Δ PSNR", "Δ SSIM", "light fields improved", "seeds", "beats the warp"], rows),
    ]


def residual_blocks(diag: Mapping | None) -> list[tuple]:
    """The table of ``scripts/residual_diagnostics.py``'s ``residuals.json`` (nothing when it was not run)."""
    if not diag:
        return []
    rows = [
        [name, split, f"{s['needed_abs']:.4f}", f"{s['added_abs']:.4f}", f"{s['amplitude']:.2f}",
         f"{s['correlation']:+.3f}", f"{100 * s['mse_gain']:+.2f} %", f"{s['best_scale']:.2f}",
         f"{100 * s['scaled_gain']:+.2f} %", s["n"]]
        for split, per in diag["splits"].items()
        for name, s in per.items()
    ]  # fmt: skip
    return [
        ("h3", "What the residual is made of (residuals.json)"),
        (
            "p",
            "Medians over light fields, reference view excluded (lfnet.evaluation.residuals): the mean |target − warp| "
            "a perfect network would add (needed), the mean |residual| the network adds (added), their ratio "
            "(amplitude), the cosine similarity of the two (correlation), the share of the warp's squared error "
            "the network removes, and the share the same residual would remove at its best single scale "
            "(per light field, correlation²). A collapsed but right residual has a small amplitude and a best "
            "scale ≫ 1; a residual that is mostly noise has a correlation near 0.",
        ),
        (
            "table",
            [
                "network",
                "split",
                "needed",
                "added",
                "amplitude",
                "correlation",
                "MSE removed",
                "best scale",
                "MSE removed at best scale",
                "n",
            ],
            rows,
        ),
    ]
