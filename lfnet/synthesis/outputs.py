"""Kept only for ``lfnet.serve.run``, which imports ``display_camera`` from here and is another change's to edit:
this file goes once it imports :func:`lfnet.display.looking_glass.display_camera` (the command that lived here is
:mod:`lfnet.synth`, a floor above the synthesis)."""

from lfnet.display.looking_glass import display_camera

__all__ = ["display_camera"]
