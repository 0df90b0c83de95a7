"""Evaluation: methods and how they predict (:mod:`.methods`), scoring per split (:mod:`.scoring`), the
timing of Table 1 (:mod:`.timing`), the speed/accuracy sweep (:mod:`.sweep`), residual diagnostics
(:mod:`.residuals`), the stage benchmark (:mod:`.bench`), and what a run writes (:mod:`.outputs`,
:mod:`.provenance`). The studies behind ``scripts/``: the predicted error's calibration (:mod:`.calibration_study`),
the learned mask against the analytic one (:mod:`.mask_study`) and what the re-cast mask misses
(:mod:`.recast_diagnostics`)."""
