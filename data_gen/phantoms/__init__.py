"""Procedural MRI-like phantoms: :func:`head` (T1-weighted head) and :func:`heart` (cardiac MRA).

Both return a :class:`lfnet.volume.Volume` fully determined by ``(seed, shape)``; the tissue intensity
tables are :data:`HEAD_TISSUES` and :data:`HEART_TISSUES`.
"""

from .head import HEAD_TISSUES, head
from .heart import HEART_TISSUES, heart

__all__ = ["HEAD_TISSUES", "HEART_TISSUES", "PHANTOMS", "head", "heart"]

PHANTOMS = {"heart": heart, "head": head}
