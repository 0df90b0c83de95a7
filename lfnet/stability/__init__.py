"""Numerical stability and resource limits at the extremes (``docs/stability.md``).

- :mod:`lfnet.stability.cost`: the cost estimate before the work (memory of the largest buffers, samples per ray),
  the one-line refusals beyond the limits and the recognition of an allocator's failure;
- :mod:`lfnet.stability.scene_checks`: the warnings where the output cannot mean much (the eye in the volume,
  views that miss it, disparities wider than the image, extreme steps and fields of view, degenerate volumes);
- :mod:`lfnet.stability.progress`: the ground truth cast view by view under a progress bar when it is long.
"""
