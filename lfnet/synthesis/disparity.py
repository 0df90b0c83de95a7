"""Depth → disparity: the paper's equations 1–3, and a check of when the Z-buffer is precise enough.

Convention (DESIGN §3, ``docs/conventions.md``):
    ``Z_c = 2·Z_b − 1``; ``Z_e = 2·Zn·Zf / (Zn + Zf − Z_c·(Zf − Zn))`` (eq. 1);
    ``d_r = B·f / Z_e − Δx`` with ``Δx = B·f / Z0`` for views sheared to converge at ``Z0`` (eq. 2);
    ``d_p = d_r·W_p / W_r`` with ``W_r = 2·f·tan(θ/2)``, θ the horizontal field of view (eq. 3).
    ``d_p`` is in pixels per grid step, positive in front of the convergence plane, and independent of the
    focal length ``f`` (it cancels): ``d_p = B·(1/Z_e − 1/Z0)·W_p / (2·tan(θ/2))``.

Precision: a Z-buffer value carries ``δZ_b`` of rounding error, which becomes a disparity error of about
``B·focal_px·(1/Zn − 1/Zf)·δZ_b`` — independent of the depth itself, and large when the near plane is close
to the eye relative to the object (``1/Zn`` large) or when ``Z_b`` is stored in float16. Linear eye depth
does not have this problem. :func:`choose_depth_path` measures the round-trip error for a camera and dtype
and says which path to use.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch

from lfnet.camera import LightFieldCamera

__all__ = [
    "DISPARITY_TOLERANCE_PX",
    "choose_depth_path",
    "eye_to_disparity",
    "roundtrip_disparity_error",
    "sensor_width",
    "zbuffer_to_disparity",
    "zbuffer_to_eye",
]

#: the largest disparity error (pixels per grid step) the Z-buffer path may introduce before the linear path
DISPARITY_TOLERANCE_PX = 0.05


def zbuffer_to_eye(zb, near: float, far: float):
    """OpenGL Z-buffer value in [0, 1] → linear eye depth (paper eq. 1). ``Z_b = 1`` gives ``far``.

    Args:
        zb: Z-buffer values (tensor or array), any shape; float16 input is computed in float32.
        near, far: the camera's clipping planes, ``0 < near < far``.

    >>> float(zbuffer_to_eye(np.array(0.0), 1.0, 3.0)), float(zbuffer_to_eye(np.array(1.0), 1.0, 3.0))
    (1.0, 3.0)
    """
    if not (0.0 < near < far):
        raise ValueError(f"need 0 < near < far; got near={near}, far={far}")
    if isinstance(zb, torch.Tensor):
        z = zb if zb.dtype in (torch.float32, torch.float64) else zb.float()
        zc = 2.0 * z.clamp(0.0, 1.0) - 1.0
        # n + f − Z_c·(f − n), written as 2n + (1 − Z_c)(f − n) so Z_c = 1 gives exactly 2n (no cancellation)
        return 2.0 * near * far / (2.0 * near + (1.0 - zc) * (far - near))
    zc = 2.0 * np.clip(np.asarray(zb, dtype=np.float64), 0.0, 1.0) - 1.0
    return 2.0 * near * far / (2.0 * near + (1.0 - zc) * (far - near))


def sensor_width(focal_length: float, fov_x_deg: float) -> float:
    """``W_r = 2·f·tan(θ/2)``: the sensor width in real units from the focal length and horizontal FOV."""
    return 2.0 * focal_length * float(np.tan(np.radians(fov_x_deg) / 2.0))


def eye_to_disparity(z_e, camera: LightFieldCamera, focal_length: float = 1.0, sensor_width_real=None):
    """Linear eye depth → disparity in pixels per grid step (paper eqs. 2–3).

    Args:
        z_e: eye depths (tensor or array, any shape, > 0).
        camera: supplies the baseline ``B``, the convergence ``Z0`` (Δx = B·f/Z0 when sheared), the image width
            ``W_p`` and the horizontal field of view.
        focal_length: ``f`` in real units (it cancels unless ``sensor_width_real`` is given).
        sensor_width_real: ``W_r``; by default ``2·f·tan(θ/2)``.

    Returns:
        Disparity ``d_p`` of the same type and shape; zero baseline gives exactly zero.
    """
    B = camera.baseline
    f = focal_length
    w_r = sensor_width_real if sensor_width_real is not None else sensor_width(f, camera.fov_x_deg)
    dx = B * f / camera.convergence if camera.convergence is not None else 0.0
    scale = camera.width / w_r
    return (B * f / z_e - dx) * scale


def zbuffer_to_disparity(zb, camera: LightFieldCamera, **kwargs):
    """Z-buffer → eye depth (eq. 1) → disparity in pixels (eqs. 2–3). ``Z_b = 1`` gives the far plane's."""
    return eye_to_disparity(zbuffer_to_eye(zb, camera.near, camera.far), camera, **kwargs)


def _depth_range(camera: LightFieldCamera, z_range: tuple[float, float] | None) -> tuple[float, float, bool]:
    z_lo, z_hi = z_range if z_range is not None else (camera.near, camera.far)
    inside = camera.near <= z_lo and z_hi <= camera.far
    return max(z_lo, camera.near), min(z_hi, camera.far), inside


def roundtrip_disparity_error(
    camera: LightFieldCamera,
    dtype: torch.dtype = torch.float32,
    z_range: tuple[float, float] | None = None,
    path: str = "zbuffer",
    n: int = 2001,
) -> float:
    """Largest disparity error (pixels per grid step) of ``depth → stored value → disparity``.

    The stored value is the Z-buffer (``path="zbuffer"``) or the linear eye depth (``path="linear"``), rounded
    to ``dtype`` as a render target of that type would hold it; the conversion runs in float32 as a shader
    would, against a float64 reference. Depths outside ``[near, far]`` cannot be represented by the Z-buffer:
    then its error is ``inf`` (linear eye depth has no such bound).

    Args:
        z_range: the eye depths of the object (default: ``near`` to ``far``).
    """
    z_lo, z_hi, inside = _depth_range(camera, z_range)
    if path == "zbuffer" and not inside:
        return float("inf")
    if path == "linear" and z_range is not None:
        z_lo, z_hi = z_range  # eye depth is not bounded by the clipping planes
    z = torch.linspace(z_lo, z_hi, n, dtype=torch.float64)
    exact = eye_to_disparity(z, camera)
    if path == "zbuffer":
        stored = camera.eye_to_zbuffer(z).to(dtype)
        if not torch.isfinite(stored).all():
            return float("inf")
        got = zbuffer_to_disparity(stored.float(), camera)
    elif path == "linear":
        stored = z.to(dtype)
        if not torch.isfinite(stored).all():
            return float("inf")
        got = eye_to_disparity(stored.float(), camera)
    else:
        raise ValueError(f"path must be 'zbuffer' or 'linear'; got {path!r}")
    err = (got.double() - exact).abs().max()
    return float(err) if torch.isfinite(err) else float("inf")


def choose_depth_path(
    camera: LightFieldCamera,
    dtype: torch.dtype = torch.float32,
    z_range: tuple[float, float] | None = None,
    tolerance: float = DISPARITY_TOLERANCE_PX,
    warn: bool = True,
) -> str:
    """``"zbuffer"`` when the Z-buffer round trip stays within ``tolerance`` pixels, else ``"linear"``.

    When the Z-buffer would be too imprecise (near plane far from the object, huge far/near ratio, float16
    storage, or an object outside ``[near, far]``) it warns — once per call — naming the measured error and
    the remedy (move the near plane towards the object, or use linear eye depth, which the pipeline then does).
    """
    err = roundtrip_disparity_error(camera, dtype, z_range, path="zbuffer")
    if err <= tolerance:
        return "zbuffer"
    if warn:
        where = f"near={camera.near:.4g}, far={camera.far:.4g}, {str(dtype).removeprefix('torch.')}"
        if err == float("inf"):
            msg = (
                f"the object's depth range {z_range} lies outside [near, far] ({where}): it is clipped and no "
                "Z-buffer can represent it; using linear eye depth — move the clipping planes"
            )
        else:
            msg = (
                f"Z-buffer disparity error {err:.3g} px exceeds {tolerance} px ({where}); using linear eye "
                "depth instead. Set the near plane close to the object to keep the Z-buffer path accurate."
            )
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
    return "linear"
