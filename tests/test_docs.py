"""The API reference (docs/reference.md, built by ``make docs``) renders exactly the public API, ``lfnet.__all__``
(issue #32); the strict build itself runs in CI (``make docs`` in ``.ci/run``)."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import lfnet

ROOT = Path(__file__).resolve().parents[1]


def _load(path: str):
    module, _, name = path.rpartition(".")
    return getattr(importlib.import_module(module), name)


def test_the_reference_renders_every_public_name_once():
    paths = re.findall(r"^:::\s+(\S+)\s*$", (ROOT / "docs" / "reference.md").read_text(), re.MULTILINE)
    rendered = [_load(p) for p in paths]
    public = [getattr(lfnet, name) for name in lfnet.__all__]
    public[lfnet.__all__.index("render")] = lfnet.render.render  # the callable subpackage: its function is rendered
    assert len(rendered) == len(set(map(id, rendered))) == len(public)
    assert {id(o) for o in rendered} == {id(o) for o in public}


def test_the_docs_build_is_strict_and_written_where_git_ignores_it():
    cfg = (ROOT / "mkdocs.yml").read_text()
    assert re.search(r"^strict: true$", cfg, re.MULTILINE) and re.search(r"^site_dir: site$", cfg, re.MULTILINE)
    assert "/site/" in (ROOT / ".gitignore").read_text().splitlines()
    assert "mkdocs build --strict" in (ROOT / "Makefile").read_text() and "make docs" in (ROOT / ".ci/run").read_text()
