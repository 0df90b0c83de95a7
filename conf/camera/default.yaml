# An 8x8 light-field camera looking at the volume's centre (world units: the volume's longest side is 1)
rows: 8
cols: 8
width: 256
height: 256
baseline: 0.006      # distance between neighbouring cameras
fov_deg: 30.0        # vertical field of view
distance: 1.9        # eye to volume centre
direction: [0.0, 0.0, 1.0]   # where the eye sits, seen from the volume (+z: in front of the face)
near: null           # default: hug the volume box (distance -/+ 0.9)
far: null
convergence: null    # eye depth where sheared views converge; null = parallel views (the paper)
clip_depth: null     # cut away everything nearer than this eye depth
