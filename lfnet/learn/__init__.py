"""Learning a residual on top of the warp: networks (:mod:`.models`), the data module that warps stored
samples on the fly (:mod:`.datamodule`), the LightningModule (:mod:`.module`) and the training run
(:mod:`.train`)."""
