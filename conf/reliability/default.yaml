# Thresholds of the reliability terms (lfnet.synthesis.reliability.ReliabilitySettings), each in pixels of
# misplacement; a pixel's score is its largest term over its threshold, and recast=auto re-casts score >= 1
disocclusion_px: 0.5     # a nearer surface lands where the warp reads a farther one (and holes: hole_px)
footprint_px: 0.5        # the bilinear read straddles a disparity jump
transparency_px: 0.75    # a semi-transparent ray's front is this far (in disparity × view offset) from its depth
outside_px: 0.5          # the read falls outside the reference image (border stretched)
hole_px: 8.0             # the misplacement given to a pixel no reference pixel lands on
min_coverage: 0.6        # forward-splat weight below which a target pixel is a hole
alpha_low: 0.02          # accumulated opacity strictly between these: a semi-transparent ray
alpha_high: 0.98
contrast_min: 0.1        # colour range around the read at which a term counts in full (flat areas cost nothing)
method: auto             # auto: gather to rank a re-cast budget, splat for recast=auto's threshold; or gather / splat
land_px: 0.5             # gather: a nearer surface lands on a pixel within this many pixels (probes; the landing search's step)
relocation: 1.0          # gather: + squared colour change to the surface that lands, / contrast_min² (0: off)
view_balance: 1.0        # gather, budgets only: each view's scores / its mean score ** this (0: off)
saturate: 0.0            # gather: a term saturates at this score (x·S / (S + x)); 0: never (2 lost 2.4 dB at 10 %, 4x baseline)
