"""Configuration: where the Hydra configs live and how a command runs on them (:mod:`.hydra`), and building a
scene (volume, transfer function, camera, render settings) from config mappings (:mod:`.scene`)."""
