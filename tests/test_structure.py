"""The package's shape (issues #9, #32, #39): one timing definition, no import cycles, every import running down the
floors of the house (none upwards), lfnet → data_gen only through the CLI or Hydra targets, scripts that only call
the package, old checkpoint targets still load, no forwarding modules, and a built wheel that runs ``lfnet-synth``
on its own."""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import torch

from lfnet.synthesis.pipeline import synthesise, time_synthesis
from lfnet.synthesis.timing import TIMING_KEYS, StageTimer, median_stages, with_total

from .conftest import smooth_random_volume

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    """Absolute ``lfnet``/``data_gen`` modules a file imports (at any depth), relative imports resolved."""
    tree = ast.parse(path.read_text())
    pkg = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    if path.name == "__init__.py":
        pkg = pkg.rsplit(".", 1)[0] + ".__init__"
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.rsplit(".", node.level)[0]
                out.add(f"{base}.{node.module}" if node.module else base)
            elif node.module:
                out.add(node.module)
                out |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in out if m.split(".")[0] in ("lfnet", "data_gen")}


def _modules() -> dict[str, Path]:
    mods = {}
    for top in ("lfnet", "data_gen"):
        for p in (ROOT / top).rglob("*.py"):
            name = ".".join(p.relative_to(ROOT).with_suffix("").parts)
            mods[name.removesuffix(".__init__")] = p
    return mods


def test_lfnet_imports_data_gen_only_from_the_cli():
    offenders = [
        f"{name} imports {m}"
        for name, path in _modules().items()
        if name.startswith("lfnet") and not name.startswith("lfnet.cli")
        for m in _imports(path)
        if m.startswith("data_gen")
    ]
    assert offenders == []


def test_no_import_cycles_between_modules():
    mods = _modules()
    graph = {}
    for name, path in mods.items():
        deps = set()
        for m in _imports(path):
            while m and m not in mods:  # "lfnet.x.func" → the module "lfnet.x"
                m = m.rpartition(".")[0]
            if m and m != name and not name.startswith(m + "."):  # a package's own __init__ is not a dependency
                deps.add(m)
        graph[name] = deps
    # a package importing its own submodules (re-exports) is not a cycle through them
    state: dict[str, int] = {}
    cycles = []

    def visit(n, stack):
        state[n] = 1
        for d in graph.get(n, ()):
            if n.startswith(d + ".") or d.startswith(n + "."):
                continue
            if state.get(d) == 1:
                cycles.append(" → ".join([*stack[stack.index(d) :], d]))
            elif d not in state:
                visit(d, [*stack, d])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    assert cycles == []


#: the floors of the house, ground first (docs/architecture.md): a module imports only from its own floor or below.
#: A top-level module (``lfnet/x.py``) or a package (``lfnet/x/``) is one room; ``lfnet/__init__.py`` loads the
#: public API by name (importlib), so it imports nothing here.
FLOORS = [
    ["lfnet.__init__", "lfnet.images", "lfnet.jsonio", "lfnet.lightfield", "lfnet.metrics", "lfnet.io"],
    ["lfnet.volume", "lfnet.transfer", "lfnet.camera"],
    ["lfnet.render", "lfnet.display", "lfnet.dataset"],
    ["lfnet.stability", "lfnet.peer"],
    ["lfnet.synthesis"],
    ["lfnet.config"],
    ["lfnet.learn", "lfnet.serve", "data_gen"],
    ["lfnet.synth", "lfnet.evaluation", "lfnet.bench"],
    ["lfnet.report"],
    ["lfnet.cli"],
]
#: imports that run up a floor, each with its reason; none are left (issue #32 removed the last three:
#: render → stability, synthesis → learn, config → synthesis)
UPWARD_ALLOWED: set[tuple[str, str]] = set()


def _room(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] == "lfnet" else parts[0]


def test_every_import_runs_down_the_house():
    floor = {room: k for k, rooms in enumerate(FLOORS) for room in rooms}
    rooms = {_room(name) for name in _modules()} - {"lfnet"}
    assert rooms <= set(floor), f"rooms with no floor in FLOORS: {sorted(rooms - set(floor))}"
    upward = set()
    for name, path in _modules().items():
        here = "lfnet.__init__" if name == "lfnet" else _room(name)
        for m in _imports(path):
            there = _room(m)
            if there == "lfnet":  # `from lfnet import x`: the top-level API names, the ground floor
                there = "lfnet.__init__"
            if floor[there] > floor[here]:
                upward.add((here, there))
    assert upward == UPWARD_ALLOWED, sorted(upward - UPWARD_ALLOWED)


def test_scripts_are_thin_entry_points():
    """``scripts/`` holds no logic of its own (issue #39): every script imports a ``main`` (or a command) from the
    package and calls it — no function or class, a handful of statements besides its docstring."""
    fat = []
    for path in sorted((ROOT / "scripts").glob("*.py")):
        tree = ast.parse(path.read_text())
        body = tree.body[1:] if ast.get_docstring(tree) else tree.body
        defs = [n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
        lines = sum(n.end_lineno - n.lineno + 1 for n in body)
        if defs or lines > 10:
            fat.append(f"{path.name}: {lines} lines of code, defines {defs}")
    assert fat == []


def test_old_checkpoint_targets_still_load(tmp_path):
    """Checkpoints store their network's ``_target_``; those written when the networks lived in ``lfnet.models``
    load through :data:`lfnet.learn.models.io.LEGACY_TARGETS` (the forwarding package is gone, issue #32)."""
    import lfnet.learn.models as new
    from lfnet.learn.models import load_network

    net = new.AngularEDSR(grid=[3, 3])
    state = {f"net.{k}": v for k, v in net.state_dict().items()}
    path = tmp_path / "old.ckpt"
    torch.save({"state_dict": state, "hyper_parameters": {"net": {"_target_": "lfnet.models.AngularEDSR",
                                                                  "grid": [3, 3]}}}, path)  # fmt: skip
    loaded = load_network(path)
    assert type(loaded) is new.AngularEDSR
    for k, v in net.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v, rtol=0, atol=0)


def test_pyproject_lists_every_package():
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(ROOT).parts) for top in ("lfnet", "data_gen") for p in
             (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts}  # fmt: skip
    conf = {"lfnet.conf"} | {f"lfnet.conf.{d.name}" for d in (ROOT / "conf").iterdir() if d.is_dir()}
    assert listed == found | conf


def test_documented_public_names_are_importable():
    """DESIGN §4's functions, at their homes since the forwarding modules went, and the top level of DESIGN §7."""
    import lfnet
    from lfnet.synthesis.disparity import eye_to_disparity, zbuffer_to_eye  # noqa: F401
    from lfnet.synthesis.warp import warp_light_field  # noqa: F401

    assert lfnet.synthesise is synthesise
    for name in ("pipeline", "warp", "disparity", "models"):
        assert not (ROOT / "lfnet" / f"{name}.py").exists() and not (ROOT / "lfnet" / name).exists()


def test_stage_timer_splits_the_heuristic_out_of_the_reference_cast(monkeypatch):
    """With a fake clock: the cast with the heuristic takes 5 ms, the colour-only one 3 ms → 3 + 2."""
    import lfnet.synthesis.timing as timing

    now = [0.0]
    monkeypatch.setattr(timing.time, "perf_counter", lambda: now[0])

    def cast(ms, value):
        def run():
            now[0] += ms / 1e3
            return value

        return run

    timer = StageTimer("cpu")
    assert timer.reference_cast(cast(5.0, "with"), cast(3.0, "plain")) == "with"
    t = timer.stages()
    assert set(t) == set(TIMING_KEYS)
    assert t["render_reference"] == pytest.approx(3.0) and t["depth_heuristic"] == pytest.approx(2.0)
    # noise that makes the colour-only cast slower gives no negative time, and the halves still add up
    timer = StageTimer("cpu")
    timer.reference_cast(cast(3.0, "with"), cast(4.0, "plain"))
    assert timer.stages()["depth_heuristic"] == 0.0 and timer.stages()["render_reference"] == pytest.approx(3.0)


def test_median_stages_sum_to_total():
    runs = [{"render_reference": 1.0, "depth_heuristic": 0.5, "disparity": 0.1, "warp": 2.0, "cnn": 0.0},
            {"render_reference": 3.0, "depth_heuristic": 0.7, "disparity": 0.3, "warp": 4.0, "cnn": 0.0},
            {"render_reference": 2.0, "depth_heuristic": 0.6, "disparity": 0.2, "warp": 3.0, "cnn": 0.0}]  # fmt: skip
    m = median_stages(runs)
    assert m == {"render_reference": 2.0, "depth_heuristic": 0.6, "layers": 0.0, "disparity": 0.2, "warp": 3.0,
                 "recast": 0.0, "cnn": 0.0, "total": pytest.approx(5.8)}  # fmt: skip
    assert with_total(runs[0])["total"] == pytest.approx(3.6)
    # with the raw cast pairs the split is the median difference, not the median of per-call clamped ones
    casts = [(3.0, 3.5), (3.4, 3.0), (3.3, 3.0), (2.9, 3.2), (3.6, 3.1)]  # differences −0.5 .4 .3 −.3 .5
    m = median_stages(runs, casts)
    assert m["depth_heuristic"] == pytest.approx(0.3) and m["render_reference"] == pytest.approx(3.3 - 0.3)
    assert m["total"] == pytest.approx(sum(m[k] for k in TIMING_KEYS))


def test_synthesis_reports_a_positive_heuristic_cost_and_stages_that_sum(peaked_tf, small_camera, monkeypatch):
    """The real pipeline, with a heuristic made 30 ms dearer than noise could hide: depth_heuristic carries it."""
    import time

    import lfnet.synthesis.pipeline as pipeline

    real_render = pipeline.render

    def render(*args, heuristics=(), **kwargs):
        if heuristics:
            time.sleep(0.03)  # tracking a heuristic costs 30 ms more than the colour-only cast
        return real_render(*args, heuristics=heuristics, **kwargs)

    monkeypatch.setattr(pipeline, "render", render)
    vol = smooth_random_volume(shape=(32, 32, 32))
    stages, res = time_synthesis(vol, peaked_tf, small_camera, repeats=5, heuristic="two_layer")
    assert 20.0 < stages["depth_heuristic"] < 60.0
    assert stages["total"] == pytest.approx(sum(stages[k] for k in TIMING_KEYS))
    one = res.timings
    assert set(one) == set(TIMING_KEYS) and all(v >= 0 for v in one.values())
    assert with_total(one)["total"] == pytest.approx(sum(one.values()))
    torch.testing.assert_close(res.lightfield[small_camera.reference_view], res.reference)


@pytest.mark.slow
def test_the_wheel_carries_the_configs_and_runs_lfnet_synth(tmp_path):
    """Build the wheel, install it without the checkout on the path, run lfnet-synth from it (~1 min)."""
    src, wheels = tmp_path / "src", tmp_path / "wheels"
    junk = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name) if src.is_dir() else (src.mkdir(), shutil.copy(ROOT / name, src / name))
    for name in ("lfnet", "data_gen", "conf"):
        shutil.copytree(ROOT / name, src / name, ignore=junk)
    # built from a copy: setuptools writes build/ and *.egg-info next to the sources
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "--no-build-isolation", "-q",
                    "-w", str(wheels)], check=True, timeout=600)  # fmt: skip
    (whl,) = wheels.glob("lfnet-*.whl")
    names = zipfile.ZipFile(whl).namelist()
    yamls = [n for n in names if n.endswith(".yaml")]
    assert "lfnet/conf/synth.yaml" in yamls and "lfnet/conf/volume/head.yaml" in yamls
    assert len(yamls) == len(list((ROOT / "conf").rglob("*.yaml")))
    # lfnet-serve's page and the view-picking script it shares with viewer.html
    assert {"lfnet/serve/static/index.html", "lfnet/serve/static/serve.js", "lfnet/display/static/lfpick.js"} <= set(
        names
    )
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(whl)],
                   check=True, timeout=600)  # fmt: skip
    out = tmp_path / "run"
    code = "import sys; from lfnet.cli.synth import main; sys.argv = ['lfnet-synth', *sys.argv[1:]]; main()"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LFNET_CONF_DIR")}
    env["PYTHONPATH"] = str(target)
    args = ["volume.shape=[24,24,24]", "camera.width=16", "camera.height=16", "camera.rows=2", "camera.cols=2",
            "gif=false", f"out={out}"]  # fmt: skip
    # -I would drop PYTHONPATH; -S keeps site-packages (the dependencies) but not the editable checkout's .pth
    probe = subprocess.run([sys.executable, "-c", "import lfnet; print(lfnet.__file__)"], env=env, cwd=tmp_path,
                           capture_output=True, text=True, check=True)  # fmt: skip
    assert probe.stdout.strip().startswith(str(target)), probe.stdout
    proc = subprocess.run([sys.executable, "-c", code, *args], env=env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (out / "views.png").is_file() and (out / "timings.json").is_file()
    # the predicted error's calibration came with the wheel (an uncalibrated prediction names itself so)
    assert "lfnet/synthesis/calibration.json" in names
    assert json.loads((out / "timings.json").read_text())["predicted"]["calibration"] != "uncalibrated"
