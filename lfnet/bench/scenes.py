"""Scenes the benchmarks share: the built-in phantoms through their Hydra targets (lfnet never imports data_gen;
:func:`lfnet.config.scene.build_volume` builds them as ``volume=head`` does)."""

from __future__ import annotations

from lfnet.config.scene import build_volume
from lfnet.volume import Volume

__all__ = ["checkout_helper", "no_checkout", "phantom"]


def phantom(kind: str, shape, seed: int = 0) -> Volume:
    """The ``head`` or ``heart`` phantom of ``shape`` (D, H, W), as ``data_gen.phantoms.<kind>(seed, shape)``."""
    return build_volume({"phantom": {"_target_": f"data_gen.phantoms.{kind}"}, "seed": seed, "shape": list(shape)})


def checkout_helper(name: str):
    """``tests.<name>`` of the source checkout (the page's warp in Python, the browser driver): the serve and
    client-warp benchmarks share them with the page tests. Raises ``ImportError`` outside a checkout."""
    import importlib
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    if not (root / "tests" / f"{name}.py").is_file():
        raise ImportError(f"tests/{name}.py is not here: this benchmark runs from the source checkout")
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    return importlib.import_module(f"tests.{name}")


def no_checkout() -> str | None:
    """Why :func:`checkout_helper` cannot work here, or ``None``."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    return None if (root / "tests" / "page_warp.py").is_file() else "needs the source checkout (tests/page_warp.py)"
