"""The tiny data set shared by the training tests, generated once per test session (~5 s)."""

from __future__ import annotations

from pathlib import Path

_CACHE: dict[str, Path] = {}


def tiny_dataset(tmp_path_factory) -> Path:
    """``lfnet-generate preset=tiny families=[head]`` (8×8 views of 16², 4 train + 2 + 2 light fields)."""
    if "head" not in _CACHE:
        from data_gen.generate import generate
        from lfnet.config.hydra import compose

        out = tmp_path_factory.mktemp("tiny_data")
        generate(compose("generate", ["preset=tiny", f"out={out}", "families=[head]", "progress=false"]))
        _CACHE["head"] = out / "head"
    return _CACHE["head"]
