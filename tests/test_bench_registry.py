"""The benchmark suite (issue 39): the registry, the record format and its validator, the one timer, the runner, the
scripts' command lines, and the tables of docs/benchmarks.md made from the runs of record."""

from __future__ import annotations

import json
import sys

import pytest

from lfnet.bench.record import ENVELOPE_KEYS, envelope, figure, median_figure, merge, target, validate
from lfnet.bench.registry import Benchmark, Measured, benchmarks
from lfnet.bench.run import RecordError, run_benchmark
from lfnet.bench.tables import figure_table, render_page, target_table, update_page
from lfnet.bench.timing import Timing, time_budget, time_call, time_interleaved

ENTRIES = benchmarks()
#: the entries whose smoke run takes about a second: run in the fast suite, the others in the slow one
FAST = ("precision", "sparse_inference")


def _good_record() -> dict:
    figs = {"psnr": figure(36.0, "dB"), "ms": figure(Timing((3.0, 1.0, 2.0)), "ms"), "n": median_figure(4.0, "")}
    return envelope("demo", {"size": 8}, figs, [target(figs, "psnr", ">=", 35.0)])


def test_figures_carry_value_unit_and_spread():
    assert figure(Timing((3.0, 1.0, 2.0)), "ms") == {"value": 2.0, "unit": "ms", "median": 2.0, "min": 1.0, "max": 3.0}
    assert figure(5, "x") == {"value": 5.0, "unit": "x", "median": 5.0, "min": 5.0, "max": 5.0}
    assert figure(2.0, "ms", [4.0, 1.0, 2.0, 3.0]) == {"value": 2.0, "unit": "ms", "median": 2.5, "min": 1.0,
                                                       "max": 4.0}  # fmt: skip
    gone = {"value": None, "unit": "dB", "median": None, "min": None, "max": None, "reason": "identical"}
    assert figure(float("inf"), "dB", reason="identical") == gone
    assert figure(2.0, "ms", bounds=(1.0, 5.0)) == {"value": 2.0, "unit": "ms", "median": 2.0, "min": 1.0, "max": 5.0}
    assert median_figure(7.0, "ms") == {"value": 7.0, "unit": "ms", "median": 7.0, "min": None, "max": None}


def test_targets_pass_fail_or_say_why():
    figs = {"a": figure(36.0, "dB"), "b": figure(None, "dB", reason="skipped")}
    assert target(figs, "a", ">=", 35) == {"figure": "a", "target": ">= 35", "passed": True}
    assert target(figs, "a", "<", 30)["passed"] is False
    assert target(figs, "b", ">=", 1) == {"figure": "b", "target": ">= 1", "passed": None, "reason": "not measured"}
    with pytest.raises(ValueError, match="unknown comparison"):
        target(figs, "a", "=>", 1)


def test_validate_accepts_the_envelope_and_names_each_problem():
    rec = _good_record()
    assert list(rec)[: len(ENVELOPE_KEYS)] == list(ENVELOPE_KEYS) and validate(rec) == []
    assert rec["commit"] is None or len(rec["commit"]) == 40
    bad = json.loads(json.dumps(rec))
    bad["figures"]["psnr"]["min"] = 99.0  # above its median
    bad["figures"]["ms"].pop("unit")
    bad["figures"]["n"] = {"value": None, "unit": "", "median": None, "min": None, "max": None}
    bad["targets"].append({"figure": "nope", "target": ">= 1", "passed": "yes"})
    bad["date"] = "yesterday"
    assert validate(bad) == [
        "date: not an ISO date ('yesterday')",
        "figures['psnr']: not min <= median <= max",
        "figures['ms']: missing unit",
        "figures['n']: value null without a reason",
        "targets[1]: no figure 'nope'",
        "targets[1]: passed not a bool",
    ]
    assert validate({k: v for k, v in rec.items() if k != "figures"}) == ["missing key: figures"]
    assert validate({**rec, "figures": {}, "targets": []}) == ["figures: none"]


def test_merge_keeps_the_benchmarks_own_fields_beside_the_envelope():
    rec = merge({"rows": [1, 2], "targets": {"old": True}}, _good_record())
    assert rec["rows"] == [1, 2] and rec["targets_detail"] == {"old": True}
    assert rec["targets"][0]["figure"] == "psnr" and validate(rec) == []


def test_the_timer_warms_up_then_keeps_every_repeat(monkeypatch):
    """With a fake clock: call k takes k ms; one warm-up call is not kept."""
    import lfnet.synthesis.timing as clock

    now, calls = [0.0], []

    def fn():
        calls.append(1)
        now[0] += len(calls) / 1e3

    monkeypatch.setattr(clock.time, "perf_counter", lambda: now[0])
    t = time_call(fn, repeats=3, warmup=1)
    assert len(calls) == 4 and t.samples == pytest.approx((2.0, 3.0, 4.0))
    assert (t.median, t.min, t.max) == pytest.approx((3.0, 2.0, 4.0))
    calls.clear()
    got = time_interleaved({"a": fn, "b": fn}, repeats=2, warmup=1)  # rounds: a b | a b after a b warm-ups
    assert got["a"].samples == pytest.approx((3.0, 5.0)) and got["b"].samples == pytest.approx((4.0, 6.0))
    assert Timing((1.0, 3.0)).scaled(1e-3).samples == pytest.approx((1e-3, 3e-3))
    with pytest.raises(ValueError, match="at least one"):
        Timing(())


def test_the_budget_timer_stops_at_its_budget(monkeypatch):
    import lfnet.bench.timing as timing
    import lfnet.synthesis.timing as clock

    now = [0.0]

    def fn():
        now[0] += 0.4  # 400 ms a call

    monkeypatch.setattr(clock.time, "perf_counter", lambda: now[0])
    monkeypatch.setattr(timing.time, "perf_counter", lambda: now[0])
    assert time_budget(fn, budget_s=1.0, max_repeats=10).samples == pytest.approx((400.0,) * 3)
    assert time_budget(fn, budget_s=0.1, max_repeats=10).samples == pytest.approx((400.0,))  # the warm-up was it


def test_a_benchmark_needs_a_smoke_size_a_name_and_a_one_line_purpose():
    def measure(p, log):
        return Measured({}, {"x": figure(1.0, "")})

    with pytest.raises(ValueError, match="no smoke size"):
        Benchmark("nosmoke", "does x", "nothing", measure, full={}, smoke=None)
    with pytest.raises(ValueError, match="name"):
        Benchmark("all", "does x", "nothing", measure, full={}, smoke={})
    with pytest.raises(ValueError, match="one line"):
        Benchmark("two_lines", "does\nx", "nothing", measure, full={}, smoke={})
    b = Benchmark("ok", "does x", "nothing", measure, full={"n": 2}, smoke={"n": 1})
    with pytest.raises(ValueError, match="no parameter m"):
        b.params(overrides={"m": 3})


@pytest.mark.parametrize("name", sorted(ENTRIES))
def test_every_entry_declares_its_purpose_sweeps_and_both_sizes(name):
    b = ENTRIES[name]
    assert b.purpose and b.sweeps and b.smoke is not None and b.full is not None
    assert set(b.smoke) <= set(b.full), "a smoke parameter the full run does not have"


def test_every_benchmark_script_runs_a_registered_entry():
    """scripts/ holds no benchmark logic: each bench script names its entry, and every entry's script exists."""
    from lfnet.bench.tables import ROOT

    scripted = {b.script for b in ENTRIES.values() if b.script}
    assert all((ROOT / s).is_file() for s in scripted)
    unported: set[str] = set()
    for path in sorted((ROOT / "scripts").glob("bench*.py")):
        rel = f"scripts/{path.name}"
        if rel in unported:
            continue
        assert rel in scripted, f"{rel} is not an entry's script"
        text = path.read_text()
        assert ("lfnet.bench.entries." in text or "lfnet.cli.bench" in text) and len(text.splitlines()) <= 15, rel


def test_lfnet_bench_list_prints_every_entry(capsys, monkeypatch):
    from lfnet.cli.bench import main

    monkeypatch.setattr(sys, "argv", ["lfnet-bench", "list"])
    with pytest.raises(SystemExit) as exit_:
        main()
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    for name, b in ENTRIES.items():
        assert f"{name:18s} {b.purpose}" in out


def test_an_invalid_record_is_refused_before_it_is_written(tmp_path):
    b = Benchmark("broken", "writes a bad figure", "nothing", lambda p, log: Measured({}, {"x": {"value": 1.0}}),
                  full={}, smoke={})  # fmt: skip
    with pytest.raises(RecordError, match=r"figures\['x'\]: missing unit"):
        run_benchmark(b, smoke=True, out=tmp_path, log=lambda s: None)
    assert not (tmp_path / "broken.json").exists()


def _smoke(name, tmp_path):
    b = ENTRIES[name]
    why = b.unavailable()
    if why:
        pytest.skip(f"{name}: {why}")
    rec = run_benchmark(b, smoke=True, out=tmp_path, log=lambda s: None)
    written = json.loads((tmp_path / f"{name}.json").read_text())
    assert validate(written) == [], validate(written)
    assert written["name"] == name and written["settings"]["size"] == "smoke"
    assert written["figures"] == rec["figures"] and len(written["figures"]) >= 1
    assert any(f["value"] is not None for f in written["figures"].values()), "nothing was measured"


@pytest.mark.parametrize("name", FAST)
def test_fast_entries_smoke_run_writes_a_valid_record(name, tmp_path):
    _smoke(name, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(set(ENTRIES) - set(FAST)))
def test_every_entry_smoke_run_writes_a_valid_record(name, tmp_path):
    _smoke(name, tmp_path)


def test_a_script_with_out_writes_its_old_fields_and_the_envelope(tmp_path):
    from lfnet.bench.entries.sparse_inference import main

    out = tmp_path / "sparse.json"
    main(["--size", "16", "--tiles", "8", "--shares", "0.05", "--layouts", "edges", "--repeats", "1", "--out",
          str(out)])  # fmt: skip
    got = json.loads(out.read_text())
    assert validate(got) == []
    assert {"command", "config", "warp_ms", "dense_ms", "rows", "every_tile_flagged", "target"} <= set(got)
    assert got["config"]["size"] == 16 and got["rows"][0]["tile"] == 8
    assert got["figures"]["dense_ms"]["value"] == pytest.approx(got["dense_ms"])


def test_tables_are_rendered_from_the_record_between_the_markers(tmp_path):
    figs = {"psnr": figure(36.25, "dB"), "ms": figure(Timing((3.0, 1.0, 2.0)), "ms")}
    rec = {**envelope("demo", {"size": "full"}, figs, [target(figs, "psnr", ">=", 40.0)]), "commit": "abcdef123456"}
    (tmp_path / "demo.json").write_text(json.dumps(rec))
    page = ("prose\n<!-- bench-table demo figures -->\nstale\n<!-- /bench-table -->\nmore prose\n"
            "<!-- bench-table demo targets -->\n<!-- /bench-table -->\n")  # fmt: skip
    out = render_page(page, tmp_path)
    assert out.startswith("prose\n<!-- bench-table demo figures -->\n<small>Generated by `lfnet-bench tables`")
    assert "stale" not in out and "more prose" in out and "commit `abcdef1234`" in out
    assert "| psnr | 36.25 | dB | 36.25 | 36.25 | 36.25 |" in figure_table(rec)
    assert "| ms | 2 | ms | 2 | 1 | 3 |" in out
    assert "| psnr | >= 40 dB | 36.25 | **no** |" in target_table(rec) and "**no**" in out
    assert render_page(out, tmp_path) == out  # idempotent
    with pytest.raises(KeyError, match="no table 'nope'"):
        render_page("<!-- bench-table demo nope -->\n<!-- /bench-table -->", tmp_path)


def test_docs_benchmarks_tables_match_the_runs_of_record():
    """docs/benchmarks.md's generated tables are what docs/results/bench/ gives (run `lfnet-bench tables`)."""
    from lfnet.bench.tables import RECORDS

    assert not update_page(check=True), "docs/benchmarks.md drifted from docs/results/bench/: run lfnet-bench tables"
    for path in sorted(RECORDS.glob("*.json")):
        rec = json.loads(path.read_text())
        assert validate(rec) == [], (path.name, validate(rec))
        # NAME.json, or NAME_PART.json: a part of the entry's sweep re-run beside its full run
        assert rec["name"] in ENTRIES and (path.stem == rec["name"] or path.stem.startswith(rec["name"] + "_"))


def test_lfnet_bench_run_and_tables_from_the_command_line(tmp_path, capsys):
    from lfnet.bench.cli import main

    assert main(["run", "precision", "--smoke", "--out", str(tmp_path), "--set", "far_ratios=[10.0]"]) == 0
    rec = json.loads((tmp_path / "precision.json").read_text())
    assert validate(rec) == [] and rec["settings"]["far_ratios"] == [10.0]
    assert {c["far_ratio"] for c in rec["cells"]} == {10.0}
    assert main(["run", "no_such_benchmark"]) == 2
    assert "unknown benchmark(s) no_such_benchmark" in capsys.readouterr().err
    assert main(["tables", "--check"]) == 0


def test_markdown_tables_of_the_entries():
    from lfnet.bench.markdown import cell, table

    assert cell(None) == "–" and cell(1234.56, "{:,.0f}") == "1 235" and cell(0.5, "{:.2f}") == "0.50"
    assert table(["a", "b"], "lr", [["x", "1"]]) == "| a | b |\n|---|---:|\n| x | 1 |"
    with pytest.raises(ValueError, match="2 columns but 1 alignments"):
        table(["a", "b"], "l", [])
