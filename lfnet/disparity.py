"""Depth → disparity: the paper's equations 1–3 (Z-buffer → NDC → eye depth → disparity).

Convention (DESIGN §3): ``Z_c = 2·Z_b − 1``; ``Z_e = 2·Zn·Zf / (Zn + Zf − Z_c·(Zf − Zn))``.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["zbuffer_to_eye"]


def zbuffer_to_eye(zb, near: float, far: float):
    """OpenGL Z-buffer value in [0, 1] → linear eye depth (paper eq. 1). ``Z_b = 1`` gives ``far``.

    Args:
        zb: Z-buffer values (tensor or array), any shape.
        near, far: the camera's clipping planes, ``0 < near < far``.

    >>> float(zbuffer_to_eye(np.array(0.0), 1.0, 3.0)), float(zbuffer_to_eye(np.array(1.0), 1.0, 3.0))
    (1.0, 3.0)
    """
    if not (0.0 < near < far):
        raise ValueError(f"need 0 < near < far; got near={near}, far={far}")
    if isinstance(zb, torch.Tensor):
        zc = 2.0 * zb.clamp(0.0, 1.0) - 1.0
        return 2.0 * near * far / (near + far - zc * (far - near))
    zc = 2.0 * np.clip(np.asarray(zb, dtype=np.float64), 0.0, 1.0) - 1.0
    return 2.0 * near * far / (near + far - zc * (far - near))
