# @package _global_
# The synthesis options (lfnet.synthesis.settings.SynthesisSettings, built by lfnet.config.scene.build_synthesis).
# The keys sit at the top level of each command's config, so `lfnet-synth recast=0.05 references=auto` works.
defaults:
  - /reliability: default   # the reliability terms' thresholds (re-casting, the blend of several references)
  - /layering: default      # how layers > 1 split and warp the rays

heuristic: two_layer  # first_hit | threshold | two_layer | peak | gradient | expected
refine_steps: 0       # fixed-point refinement of the warp (0 = the paper's single read)
recast: 0             # ray-cast exactly where the warp is unreliable: 0 (off) | a fraction of the pixels | auto
layers: 1             # depth layers per reference ray, 1-8 | auto (from a probe; 1 = single depth; layering/ tunes them)
references: 1         # reference views ray-cast and blended: 1 (the paper's) | N | auto (from the disparity spread)
depth_path: auto      # zbuffer | linear | auto (Z-buffer unless too imprecise)
mask: analytic        # what ranks the pixels to re-cast: analytic (the reliability score) | learned
mask_checkpoint: null # the learned mask (lfnet-train experiment=mask_head checkpoint), with mask=learned
render_backend: auto  # auto (numba on the CPU, torch on CUDA) | numba | torch
warp_backend: auto    # auto | numba | kornia
predict: true         # predict the light field's PSNR against the exact one (timings.json "predicted")
target_psnr: null     # plan: the fastest light field predicted to reach this PSNR in dB (lfnet.synthesis.planner)
budget_ms: null       # plan: the best predicted light field within this many ms (not with target_psnr)
check_rays: 4096      # the check: estimate the PSNR from at most this many exact rays, with a 95 % interval (0 = off)
