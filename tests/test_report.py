"""``lfnet-report`` end to end on the evaluation of the tiny data set (fixtures from ``tests/eval_fixtures.py``)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from lfnet.report.build import SECTIONS, _find_sweep, build_report


@pytest.fixture(scope="module")
def report(eval_run, tmp_path_factory) -> dict:
    """The report of the evaluation fixture, through the command's config and entry function (the console
    script itself is run by ``test_report_cli_rejects_a_missing_folder``)."""
    from lfnet.cli.report import report_cmd
    from lfnet.config.hydra import compose

    out = tmp_path_factory.mktemp("report")
    report_cmd(compose("report", [f"eval.dir={eval_run}", f"out={out}", f"bench={out / 'no_bench.json'}"]))
    md, page = (out / "report.md").read_text(), (out / "report.html").read_text()
    sections = re.findall(r"^## (.+)$", md, flags=re.M)
    return {"out": out, "md": md, "html": page, "sections": sections, "figures": sorted(out.glob("figures/*.png"))}


def test_report_has_every_section(report):
    assert report["sections"][: len(SECTIONS)] == list(SECTIONS)
    for title in SECTIONS:
        assert f"\n## {title}\n" in report["md"]
        assert f"<h2>{title}</h2>" in report["html"]


def test_report_figures_exist_and_are_inlined(report, eval_run):
    refs = re.findall(r"!\[[^\]]*\]\((figures/[^)]+\.png)\)", report["md"])
    names = {Path(r).name for r in refs}
    run = json.loads((eval_run / "run.json").read_text())
    ckpt = next(m["name"] for m in run["methods"] if m["kind"] == "ckpt").replace(":", "_")
    for stem in (
        "preview",
        "heatmap_train",
        "heatmap_unseen_tf",
        "heatmap_change_train",
        "examples_unseen_volume",
        f"residual_{ckpt}",
        "residual_model_Identity",
        "timings",
        "speed_accuracy",
    ):
        assert any(n.startswith(stem) for n in names), (stem, sorted(names))
    for r in refs:
        p = report["out"] / r
        assert p.is_file() and p.stat().st_size > 1000 and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert set(report["figures"]) == {report["out"] / r for r in refs}
    # self-contained: every image is a data URI, nothing is fetched
    imgs = re.findall(r'<img src="([^"]+)"', report["html"])
    assert len(imgs) == len(refs) and all(s.startswith("data:image/png;base64,") for s in imgs)
    assert "http://" not in report["html"] and "https://" not in report["html"]


def test_report_numbers_come_from_the_run(report, eval_run):
    metrics = json.loads((eval_run / "metrics.json").read_text())
    e = metrics["unseen_volume"]["warp:threshold+refine2"]["psnr"]
    assert f"{e['mean']:.2f} ± {e['std']:.2f} (n={e['n']})" in report["md"]
    t = json.loads((eval_run / "timings.json").read_text())["methods"]["warp:two_layer"]
    assert f"{t['speedup']:.1f}×" in report["md"]
    run = json.loads((eval_run / "run.json").read_text())
    assert run["commit"] is None or run["commit"] in report["md"]
    assert run["host"] in report["md"] and "preset tiny" in report["md"]
    sw = json.loads((eval_run / "sweep" / "sweep.json").read_text())
    assert f"**{sw['recommendation']['label']}**" in report["md"] and sw["recommendation"]["rule"] in report["md"]
    assert "time only, PSNR n/a" in report["md"]
    if run["lpips"]["available"] is False:
        assert "LPIPS n/a: " in report["md"]
    assert "| ST-LPIPS (alex) | available |" in report["md"]  # provenance; the 16² views are too small for it:
    assert "ST-LPIPS n/a: ST-LPIPS failed on (16, 16) images" in report["md"]
    diag = json.loads((eval_run / "residuals.json").read_text())["splits"]
    (name, s), = diag["unseen_tf"].items()  # fmt: skip
    assert s["n"] == 2 and 0 <= s["added_abs"] and s["needed_abs"] > 0
    assert f"| {name} | unseen_tf | {s['needed_abs']:.4f} | {s['added_abs']:.4f} |" in report["md"]
    assert f"{s['needed_abs']:.4f}" in (eval_run / "residuals.md").read_text()  # the script's own table


def test_report_says_what_is_missing(report, eval_run, tmp_path):
    assert "bench.json not found" in report["md"]
    assert _find_sweep(eval_run, None) == eval_run / "sweep" / "sweep.json"
    assert _find_sweep(eval_run, tmp_path) is None and _find_sweep(tmp_path, None) is None
    with pytest.raises(FileNotFoundError, match="not an lfnet-eval folder"):
        build_report(tmp_path, tmp_path / "out")


def test_report_cli_rejects_a_missing_folder(tmp_path):
    exe = Path(sys.executable).with_name("lfnet-report")
    bad = subprocess.run(
        [str(exe), f"eval.dir={tmp_path / 'missing'}", f"out={tmp_path / 'x'}"],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert bad.returncode == 2 and "not an lfnet-eval folder" in bad.stderr
