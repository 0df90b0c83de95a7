"""Evaluation: methods and how they predict (:mod:`.methods`), scoring per split (:mod:`.scoring`), the
timing of Table 1 (:mod:`.timing`), the speed/accuracy sweep (:mod:`.sweep`), residual diagnostics
(:mod:`.residuals`), the stage benchmark (:mod:`.bench`), and what a run writes (:mod:`.outputs`,
:mod:`.provenance`)."""
