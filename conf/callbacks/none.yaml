# no callbacks (no checkpoints)
