"""Rebuilding the scene of a stored data-set sample from its ids, for re-rendering it (``lfnet-eval``'s timing).

``lfnet`` reaches this through the Hydra ``_target_`` ``timing.scenes`` of ``conf/eval.yaml``, so that it never
imports ``data_gen`` itself.
"""

from __future__ import annotations

from collections.abc import Mapping

__all__ = ["dataset_scene"]


def dataset_scene(manifest: Mapping, item: Mapping, cache: dict | None = None):
    """``(volume, tf, render_kwargs)`` of a data-set sample, rebuilt from the manifest's generating config.

    Raises:
        FileNotFoundError: when the sample's volume file is not where the config says.
    """
    from data_gen.generate import render_kwargs
    from data_gen.sampling import SubjectCache, make_tf

    cfg = manifest["config"]
    cache = {} if cache is None else cache
    if "subjects" not in cache:
        cache["subjects"] = SubjectCache(cfg[cfg["family"]], cfg["volumes"], capacity=4)
    volume = cache["subjects"].get(item["volume_id"])
    return volume, make_tf(item["tf_id"]), render_kwargs(cfg["render"])
