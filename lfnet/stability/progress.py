"""Long but feasible work under a progress bar with an ETA: the exact light field cast view by view.

A cast of every view is one parallel pass when it is short. When the estimate (seconds per view, measured on the
reference cast, × views) is longer than :data:`PROGRESS_AFTER_S`, the views are cast in groups under a ``tqdm``
bar on stderr, whose rate gives the ETA. Views are independent (each ray is marched alone; jitter offsets are
drawn per view), so the grouped cast is the same image as the single pass.
"""

from __future__ import annotations

import math

import torch

__all__ = ["PROGRESS_AFTER_S", "cast_all_views", "is_long"]

#: estimated seconds beyond which a cast of all views shows a progress bar
PROGRESS_AFTER_S = 5.0
#: seconds of work per group of views under the bar (so the bar moves about twice a second)
_GROUP_S = 0.5


def is_long(seconds_per_view: float | None, n_views: int, after_s: float = PROGRESS_AFTER_S) -> bool:
    """Whether ``n_views`` casts of ``seconds_per_view`` each are long enough for a progress bar."""
    return seconds_per_view is not None and seconds_per_view * n_views > after_s


def cast_all_views(
    volume,
    tf,
    camera,
    settings,
    device,
    seconds_per_view: float | None = None,
    *,
    after_s: float = PROGRESS_AFTER_S,
    label: str = "ground truth",
    heuristics=("two_layer",),
) -> torch.Tensor:
    """``[V, 3, H, W]`` colour of every view of ``camera`` (on the CPU), under a progress bar when it is long.

    Args:
        seconds_per_view: the estimated time of one view's cast (``None``: short, one pass, no bar).
        after_s: the estimated total beyond which the bar is shown (see :func:`is_long`).
        label: the bar's description.
        heuristics: as :func:`lfnet.render.render` (the same work as the single pass).
    """
    from lfnet.render import render

    V = camera.n_views
    if not is_long(seconds_per_view, V, after_s):
        res = render(volume, tf, camera, views="all", heuristics=heuristics, settings=settings, device=device)
        return res.rgb.cpu()
    from tqdm import tqdm

    group = max(1, min(V, int(math.floor(_GROUP_S / max(seconds_per_view, 1e-9)))))
    out = torch.empty(V, 3, camera.height, camera.width)
    with tqdm(total=V, desc=label, unit="view", leave=False, dynamic_ncols=True) as bar:
        for start in range(0, V, group):
            views = list(range(start, min(V, start + group)))
            res = render(volume, tf, camera, views=views, heuristics=heuristics, settings=settings, device=device)
            out[start : start + len(views)] = res.rgb.cpu()
            bar.update(len(views))
    return out
