"""Several seeds of one network in the report: grouping by the ``_s<seed>`` suffix, mean ± spread over seeds, and
a verdict that counts a gain only when it exceeds the spread (hand-made metrics, exact answers)."""

from __future__ import annotations

import math

import pytest

from lfnet.report.tables import seed_groups, seed_spread, verdict_blocks

BASE = "warp:two_layer"
SPLITS = ["unseen_volume", "unseen_tf"]


def _entry(psnr: float, ssim: float, n: int = 4) -> dict:
    return {"psnr": {"mean": psnr, "std": 0.0, "n": n}, "ssim": {"mean": ssim, "std": 0.0, "n": n}}


def _data(changes: dict[str, list[tuple[float, float, list[float]]]]):
    """``metrics.json`` and ``per_lightfield.csv`` rows: the warp scores 26 dB / 0.8 on every light field; each
    network (name → one (Δ PSNR, Δ SSIM, per-light-field Δ PSNR) per split) is the warp plus those changes."""
    metrics, rows = {}, []
    for k, s in enumerate(SPLITS):
        metrics[s] = {BASE: _entry(26.0, 0.8)}
        rows += [{"split": s, "method": BASE, "index": str(i), "psnr": "26.0"} for i in range(4)]
        for name, per_split in changes.items():
            d_psnr, d_ssim, per_lf = per_split[k]
            metrics[s][name] = _entry(26.0 + d_psnr, 0.8 + d_ssim)
            rows += [{"split": s, "method": name, "index": str(i), "psnr": str(26.0 + d)} for i, d in enumerate(per_lf)]
    return metrics, rows


def _table(blocks) -> tuple[list[str], list[list[str]]]:
    (_, head, rows), = [b for b in blocks if b[0] == "table"]  # fmt: skip
    return head, rows


def test_seed_groups():
    names = ["warp:two_layer", "ckpt:ours_s0", "ckpt:edsr", "ckpt:ours_s1", "ckpt:ours_s2", "ckpt:ours_s0+refine2",
             "ckpt:ours_s1+refine2", "ckpt:lone_s7", "ckpt:a_s1_s2", "ckpt:a_s1_s3"]  # fmt: skip
    assert seed_groups(names) == {
        "ckpt:ours_s{0,1,2}": ["ckpt:ours_s0", "ckpt:ours_s1", "ckpt:ours_s2"],
        "ckpt:ours_s{0,1}+refine2": ["ckpt:ours_s0+refine2", "ckpt:ours_s1+refine2"],
        "ckpt:a_s1_s{2,3}": ["ckpt:a_s1_s2", "ckpt:a_s1_s3"],
    }
    # seeds of networks correcting different warps are not one network's repeats
    diff_to = {"ckpt:ours_s0": "warp:two_layer", "ckpt:ours_s1": "warp:peak"}
    assert seed_groups(list(diff_to), diff_to) == {}
    assert seed_groups(["ckpt:ours", "warp:peak"]) == {}


def test_seed_spread_is_the_sample_standard_deviation():
    assert seed_spread([0.3, 0.25, 0.35]) == pytest.approx((0.3, 0.05))
    mean, spread = seed_spread([0.4])
    assert mean == 0.4 and math.isnan(spread)
    assert all(math.isnan(x) for x in seed_spread([]))


def test_verdict_folds_seeds_into_mean_and_spread():
    quarter = [0.3, 0.3, 0.3, -0.1]  # 3 of 4 light fields improve
    metrics, rows = _data(
        {
            # real: +0.30 ± 0.05 dB and +0.0025 ± 0.0005 SSIM on both splits
            "ckpt:ours_s0": [(0.30, 0.0020, quarter)] * 2,
            "ckpt:ours_s1": [(0.25, 0.0030, quarter)] * 2,
            "ckpt:ours_s2": [(0.35, 0.0025, quarter)] * 2,
            # positive on average, not beyond the spread: +0.1 ± 0.4 dB
            "ckpt:edsr_s0": [(0.5, 0.001, quarter)] * 2,
            "ckpt:edsr_s1": [(-0.3, 0.001, [-0.1, 0.1, 0.1, 0.1])] * 2,
            "ckpt:edsr_s2": [(0.1, 0.001, quarter)] * 2,
            # one run: the old rule, no spread
            "ckpt:single": [(0.2, 0.001, quarter), (-0.2, 0.001, [-0.2] * 4)],
        }
    )
    diff_to = dict.fromkeys(["ckpt:ours_s0", "ckpt:ours_s1", "ckpt:ours_s2", "ckpt:edsr_s0", "ckpt:edsr_s1",
                             "ckpt:edsr_s2", "ckpt:single"], BASE)  # fmt: skip
    head, table = _table(verdict_blocks(SPLITS, metrics, rows, diff_to))
    assert head == ["network", "split", "Δ PSNR", "Δ SSIM", "light fields improved", "seeds", "beats the warp"]
    assert table == [
        ["ckpt:ours_s{0,1,2}", "unseen_volume", "+0.300 ± 0.050", "+0.0025 ± 0.0005", "75 ± 0 %", "3", "**yes**"],
        ["ckpt:ours_s{0,1,2}", "unseen_tf", "+0.300 ± 0.050", "+0.0025 ± 0.0005", "75 ± 0 %", "3", "**yes**"],
        ["ckpt:edsr_s{0,1,2}", "unseen_volume", "+0.100 ± 0.400", "+0.0010 ± 0.0000", "75 ± 0 %", "3",
         "no (within the spread)"],
        ["ckpt:edsr_s{0,1,2}", "unseen_tf", "+0.100 ± 0.400", "+0.0010 ± 0.0000", "75 ± 0 %", "3",
         "no (within the spread)"],
        ["ckpt:single", "unseen_volume", "+0.200", "+0.0010", "75 %", "1", "**yes**"],
        ["ckpt:single", "unseen_tf", "-0.200", "+0.0010", "0 %", "1", "no"],
    ]  # fmt: skip


def test_verdict_needs_the_ssim_gain_beyond_its_spread_too():
    lfs = [0.2] * 4
    metrics, rows = _data(
        {f"ckpt:n_s{i}": [(0.2 + 0.01 * i, d, lfs)] * 2 for i, d in enumerate((0.004, -0.002, 0.001))}
    )
    diff_to = dict.fromkeys(metrics["unseen_tf"].keys() - {BASE}, BASE)
    _, table = _table(verdict_blocks(SPLITS, metrics, rows, dict(sorted(diff_to.items()))))
    # PSNR +0.21 ± 0.01 (real), SSIM +0.001 ± 0.003 (not): the network does not count as beating the warp
    assert [r[2:] for r in table] == [
        ["+0.210 ± 0.010", "+0.0010 ± 0.0030", "100 ± 0 %", "3", "no (within the spread)"]
    ] * 2
    # and a mean loss is a plain no
    metrics, rows = _data({f"ckpt:n_s{i}": [(-0.1, 0.001, lfs)] * 2 for i in range(2)})
    _, table = _table(verdict_blocks(SPLITS, metrics, rows, {"ckpt:n_s0": BASE, "ckpt:n_s1": BASE}))
    assert [r[-1] for r in table] == ["no", "no"]


def test_methods_table_shows_st_lpips_and_seed_rows(tmp_path):
    from lfnet.report.markup import render_markdown
    from lfnet.report.sections import ReportContext, methods_section

    def entry(psnr, st):
        return {"psnr": {"mean": psnr, "std": 0.5, "n": 4}, "ssim": {"mean": 0.8, "std": 0.01, "n": 4},
                "lpips": None, "lpips_unavailable": "AlexNet weights not found",
                "st_lpips": {"mean": st, "std": 0.002, "n": 4}}  # fmt: skip

    names = {BASE: (26.0, 0.05), "ckpt:ours_s0": (26.2, 0.04), "ckpt:ours_s1": (26.4, 0.03)}
    metrics = {s: {n: entry(*v) for n, v in names.items()} for s in SPLITS}
    kinds = [{"name": n, "kind": "warp" if n == BASE else "ckpt", "heuristic": "two_layer", "refine_steps": 0}
             for n in names]  # fmt: skip
    ctx = ReportContext(tmp_path, tmp_path, {"data": {"grid": [8, 8]}, "methods": kinds}, metrics)
    md = render_markdown(methods_section(ctx))
    assert "| warp:two_layer | ST-LPIPS (alex) | 0.0500 ± 0.0020 (n=4) | 0.0500 ± 0.0020 (n=4) |" in md
    assert "| ckpt:ours_s{0,1} | PSNR | 26.30 ± 0.14 over seeds (seeds=2) |" in md
    assert "| ckpt:ours_s{0,1} | ST-LPIPS (alex) | 0.0350 ± 0.0071 over seeds (seeds=2) |" in md
    assert "| LPIPS |" not in md and "LPIPS n/a: AlexNet weights not found" in md
