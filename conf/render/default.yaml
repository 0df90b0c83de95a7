# Ray-marching settings (lfnet.render.RenderSettings)
step: null                 # world units; null = half a voxel
early_termination: 0.99    # stop a ray at this accumulated opacity; null = never
empty_space_skipping: true
brick_size: 8
shading: false             # Blinn-Phong from the gradient
background: [0.0, 0.0, 0.0]
dtype: float32
