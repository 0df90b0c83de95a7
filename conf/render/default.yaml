# Ray-marching settings (lfnet.render.RenderSettings)
step: null                 # world units; null = half a voxel
early_termination: 0.99    # stop a ray at this accumulated opacity; null = never
empty_space_skipping: true
brick_size: 8
shading: false             # Blinn-Phong from the gradient
gradient: sobel            # with shading: sobel (smoother, the default) | central differences
surface_steps: 2           # with shading: regula-falsi steps onto a steep slab's crossing (0: its centroid)
background: [0.0, 0.0, 0.0]
dtype: float32
preintegrated: true        # pre-integrated TF over each slab (docs/benchmarks.md); false = the paper's / VTK's point sampling
preintegration_size: 256   # nodes per axis of the (front, back) segment table
jitter: false              # random per-pixel lattice offset in [0, step), seeded
jitter_seed: 0
max_samples_per_ray: 65536 # the marching budget: a step that needs more samples per ray is refused (docs/stability.md)
memory_fraction: 0.8       # a run whose estimated memory exceeds this share of the available memory is refused
