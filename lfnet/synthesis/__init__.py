"""Synthesis: a light field from one ray-cast reference view.

Depth → disparity (:mod:`.disparity`), backward warp (:mod:`.warp`), the pipeline with its stage timer
(:mod:`.pipeline`, :mod:`.timing`) and the files ``lfnet-synth`` writes (:mod:`.outputs`).
"""
