"""Synthesis: a light field from one ray-cast reference view.

Depth → disparity (:mod:`.disparity`), backward warp (:mod:`.warp`), the pipeline with its stage timer
(:mod:`.pipeline`, :mod:`.timing`), the learned residual's stage (:mod:`.residual`: the networks are handed in,
never imported) and the files ``lfnet-synth`` and a result's ``save`` write (:mod:`.files`; the command itself is
:mod:`lfnet.synth`, a floor up).
"""
