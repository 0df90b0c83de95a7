"""Scenes the benchmarks share: the built-in phantoms through their Hydra targets (lfnet never imports data_gen;
:func:`lfnet.config.scene.build_volume` builds them as ``volume=head`` does)."""

from __future__ import annotations

from lfnet.config.scene import build_volume
from lfnet.volume import Volume

__all__ = ["phantom"]


def phantom(kind: str, shape, seed: int = 0) -> Volume:
    """The ``head`` or ``heart`` phantom of ``shape`` (D, H, W), as ``data_gen.phantoms.<kind>(seed, shape)``."""
    return build_volume({"phantom": {"_target_": f"data_gen.phantoms.{kind}"}, "seed": seed, "shape": list(shape)})
