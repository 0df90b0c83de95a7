"""Light-field cameras: a rows×cols grid of parallel perspective views on a plane.

Convention (DESIGN §3, ``docs/conventions.md``):
    All views share orientation, field of view and resolution (parallel optical axes, no toe-in). The eye
    given to the camera is the *reference* view ``(rows // 2, cols // 2)``; view ``(row, col)`` sits at
    ``eye + (col − c_ref)·B·right − (row − r_ref)·B·up``. With ``convergence=Z0`` the views are sheared
    (off-axis): each view's image window is shifted so that the reference axis point at eye depth ``Z0``
    projects to the image centre in every view; the principal-point offset is then ``Δx = B·f / Z0``.

    Pixel ``(px, py)`` has its centre at ``(px + 0.5, py + 0.5)``; ``py`` grows downwards (row 0 at the top).
    Depth is reported as an OpenGL Z-buffer value ``Z_b ∈ [0, 1]`` (0 at ``near``, 1 at ``far``) or as linear
    eye depth ``Z_e`` (distance along the optical axis, not along the ray).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from lfnet.lightfield import reference_index, reference_view

__all__ = ["LightFieldCamera", "RayBundle", "random_camera"]


@dataclass
class RayBundle:
    """Rays of several views, flattened view-major (all pixels of the first requested view first).

    Attributes:
        origins: ``[N, 3]`` world-space ray origins (the view's eye).
        directions: ``[N, 3]`` unit directions.
        z_per_t: ``[N]`` eye depth per unit distance along the ray (``dir · forward``), so ``Z_e = t·z_per_t``.
        t_min: ``[N]`` distance at which marching may start (near plane / clipping plane).
        t_max: ``[N]`` distance at which marching must stop (far plane).
        views: the view indices in the order they appear.
        height, width: image size; ``N = len(views)·height·width``.
    """

    origins: torch.Tensor
    directions: torch.Tensor
    z_per_t: torch.Tensor
    t_min: torch.Tensor
    t_max: torch.Tensor
    views: list[int]
    height: int
    width: int

    def __len__(self) -> int:
        return int(self.origins.shape[0])

    def select(self, index: torch.Tensor) -> RayBundle:
        """The rays at ``index`` (flat, into this bundle), as a bundle of ``len(index)`` one-pixel views."""
        return RayBundle(self.origins[index], self.directions[index], self.z_per_t[index], self.t_min[index],
                         self.t_max[index], list(range(int(index.numel()))), 1, 1)  # fmt: skip


def _as_vec(v, name: str) -> np.ndarray:
    arr = np.asarray(v, dtype=np.float64).reshape(-1)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"{name} must be three finite numbers; got {v!r}")
    return arr


@dataclass(frozen=True)
class LightFieldCamera:
    """A grid of parallel perspective cameras (see the module docstring for the conventions).

    Args:
        rows, cols: grid shape (≥ 1 each).
        baseline: distance ``B`` between neighbouring cameras, world units (≥ 0).
        fov_deg: *vertical* field of view in degrees, in (0, 180).
        width, height: image size in pixels (≥ 1).
        near, far: clipping planes as eye depths, ``0 < near < far``.
        eye: the reference view's position; ``target``: the point it looks at; ``up``: approximate up.
        convergence: eye depth ``Z0`` where sheared views converge; ``None`` for parallel (non-sheared) views.
        clip_depth: optional clipping plane with its normal along the view direction, at this eye depth:
            everything nearer is cut away (the paper clips to reveal inner structure).

    >>> cam = LightFieldCamera(8, 8, 0.01, 30.0, 64, 64, 1.0, 3.0, (0, 0, 2), (0, 0, 0), (0, 1, 0))
    >>> cam.n_views, cam.reference_index, cam.reference_view
    (64, (4, 4), 36)
    """

    rows: int = 8
    cols: int = 8
    baseline: float = 0.006
    fov_deg: float = 30.0
    width: int = 256
    height: int = 256
    near: float = 1.2
    far: float = 3.2
    eye: tuple[float, float, float] = (0.0, 0.0, 2.2)
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    convergence: float | None = None
    clip_depth: float | None = None
    _basis: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("rows", "cols", "width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or v < 1:
                raise ValueError(f"{name} must be a positive integer; got {v!r}")
        if not (math.isfinite(self.baseline) and self.baseline >= 0):
            raise ValueError(f"baseline must be finite and >= 0; got {self.baseline}")
        if not (0.0 < self.fov_deg < 180.0):
            raise ValueError(f"fov_deg must lie in (0, 180); got {self.fov_deg}")
        if not (math.isfinite(self.near) and math.isfinite(self.far) and 0.0 < self.near < self.far):
            raise ValueError(f"need 0 < near < far (finite); got near={self.near}, far={self.far}")
        if self.convergence is not None and not (math.isfinite(self.convergence) and self.convergence > 0):
            raise ValueError(f"convergence must be a positive eye depth or None; got {self.convergence}")
        if self.clip_depth is not None and not math.isfinite(self.clip_depth):
            raise ValueError(f"clip_depth must be finite or None; got {self.clip_depth}")
        eye, target, up = _as_vec(self.eye, "eye"), _as_vec(self.target, "target"), _as_vec(self.up, "up")
        fwd = target - eye
        if np.linalg.norm(fwd) < 1e-12:
            raise ValueError("eye and target must differ")
        fwd = fwd / np.linalg.norm(fwd)
        right = np.cross(fwd, up)
        if np.linalg.norm(right) < 1e-9 * max(np.linalg.norm(up), 1e-300):
            raise ValueError(f"up {tuple(up)} must not be parallel to the view direction {tuple(fwd)}")
        right /= np.linalg.norm(right)
        true_up = np.cross(right, fwd)
        object.__setattr__(self, "eye", tuple(float(v) for v in eye))
        object.__setattr__(self, "target", tuple(float(v) for v in target))
        object.__setattr__(self, "up", tuple(float(v) for v in up))
        object.__setattr__(self, "_basis", np.stack([right, true_up, fwd]))

    # ------------------------------------------------------------------ geometry
    @property
    def right(self) -> np.ndarray:
        return self._basis[0].copy()

    @property
    def true_up(self) -> np.ndarray:
        return self._basis[1].copy()

    @property
    def forward(self) -> np.ndarray:
        return self._basis[2].copy()

    @property
    def grid(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def n_views(self) -> int:
        return self.rows * self.cols

    @property
    def reference_index(self) -> tuple[int, int]:
        return reference_index(self.grid)

    @property
    def reference_view(self) -> int:
        return reference_view(self.grid)

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def tan_half_fov_y(self) -> float:
        return math.tan(math.radians(self.fov_deg) / 2.0)

    @property
    def tan_half_fov_x(self) -> float:
        return self.tan_half_fov_y * self.aspect

    @property
    def fov_x_deg(self) -> float:
        """Horizontal field of view θ (used for the sensor width ``W_r = 2·f·tan(θ/2)``)."""
        return math.degrees(2.0 * math.atan(self.tan_half_fov_x))

    @property
    def focal_px(self) -> float:
        """Focal length in pixels: ``W_p / (2·tan(θ/2))`` (square pixels: the same for rows)."""
        return self.width / (2.0 * self.tan_half_fov_x)

    def view_offset(self, view: int) -> tuple[int, int]:
        """``(col − c_ref, row − r_ref)`` of a view index."""
        r, c = divmod(int(view), self.cols)
        r0, c0 = self.reference_index
        return (c - c0, r - r0)

    def view_position(self, view: int) -> np.ndarray:
        dc, dr = self.view_offset(view)
        return np.asarray(self.eye) + dc * self.baseline * self.right - dr * self.baseline * self.true_up

    def resolve_views(self, views) -> list[int]:
        """``"all"`` | ``"reference"`` | an int | a list of indices → a list of view indices."""
        if isinstance(views, str):
            if views == "all":
                return list(range(self.n_views))
            if views == "reference":
                return [self.reference_view]
            raise ValueError(f"views must be 'all', 'reference' or a list of indices; got {views!r}")
        if isinstance(views, int | np.integer):
            views = [int(views)]
        out = [int(v) for v in views]
        if not out:
            raise ValueError("views must not be empty")
        bad = [v for v in out if not 0 <= v < self.n_views]
        if bad:
            raise ValueError(f"view indices {bad} out of range for a {self.rows}×{self.cols} grid")
        return out

    def with_(self, **changes) -> LightFieldCamera:
        """A copy with some fields changed (e.g. ``cam.with_(width=64, height=64)``)."""
        return replace(self, **changes)

    # ------------------------------------------------------------------ rays
    def rays(self, views="all", device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32) -> RayBundle:
        """Rays for every pixel of the requested views in one batch (view-major, then row, then column).

        The marching range ``[t_min, t_max]`` covers eye depths ``[max(near, clip_depth), far]``.
        """
        idx = self.resolve_views(views)
        H, W = self.height, self.width
        # camera-space direction with forward component 1: its (x, y) are image-plane coordinates at depth 1
        xs = (2.0 * (np.arange(W) + 0.5) / W - 1.0) * self.tan_half_fov_x
        ys = (1.0 - 2.0 * (np.arange(H) + 0.5) / H) * self.tan_half_fov_y
        gx, gy = np.meshgrid(xs, ys)  # [H, W]
        offsets = np.asarray([self.view_offset(v) for v in idx], dtype=np.float64)  # [V, 2] (dc, dr)
        if self.convergence is not None:
            # shear: the window moves so that the reference-axis point at depth Z0 stays at the centre
            shift_x = -offsets[:, 0] * self.baseline / self.convergence
            shift_y = offsets[:, 1] * self.baseline / self.convergence
        else:
            shift_x = np.zeros(len(idx))
            shift_y = np.zeros(len(idx))
        cx = gx[None] + shift_x[:, None, None]  # [V, H, W]
        cy = gy[None] + shift_y[:, None, None]
        basis = self._basis
        d = (
            cx[..., None] * basis[0] + cy[..., None] * basis[1] + basis[2]
        )  # world direction with unit forward component
        norm = np.linalg.norm(d, axis=-1, keepdims=True)
        dirs = d / norm
        z_per_t = 1.0 / norm[..., 0]
        origins = np.stack([self.view_position(v) for v in idx])  # [V, 3]
        origins = np.broadcast_to(origins[:, None, None, :], dirs.shape)
        z_start = self.near if self.clip_depth is None else max(self.near, self.clip_depth)
        t_min = z_start / z_per_t
        t_max = self.far / z_per_t

        def _t(a):
            return torch.tensor(np.ascontiguousarray(a).reshape(-1, *a.shape[3:]), dtype=dtype, device=device)

        return RayBundle(
            origins=_t(origins),
            directions=_t(dirs),
            z_per_t=_t(z_per_t[..., None])[:, 0],
            t_min=_t(t_min[..., None])[:, 0],
            t_max=_t(t_max[..., None])[:, 0],
            views=idx,
            height=H,
            width=W,
        )

    # ------------------------------------------------------------------ projection / Z-buffer
    def projection_matrix(self) -> np.ndarray:
        """The OpenGL perspective projection (camera looks down −z) whose depth defines the Z-buffer."""
        n, f = self.near, self.far
        t = n * self.tan_half_fov_y
        r = n * self.tan_half_fov_x
        return np.array(
            [
                [n / r, 0, 0, 0],
                [0, n / t, 0, 0],
                [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)],
                [0, 0, -1, 0],
            ]
        )

    def view_matrix(self, view: int | None = None) -> np.ndarray:
        """World → camera (OpenGL: x right, y up, looking down −z) for a view (default: the reference)."""
        pos = np.asarray(self.eye) if view is None else self.view_position(view)
        R = np.stack([self.right, self.true_up, -self.forward])
        M = np.eye(4)
        M[:3, :3] = R
        M[:3, 3] = -R @ pos
        return M

    def eye_to_zbuffer(self, z_e):
        """Linear eye depth → OpenGL Z-buffer value in [0, 1] (inverse of the paper's eq. 1).

        ``Z_b = (Z_c + 1)/2`` with ``Z_c = (Zf + Zn − 2·Zn·Zf / Z_e) / (Zf − Zn)``; values are clamped to [0, 1].
        Works on numpy arrays and tensors (computed in the input's dtype).
        """
        n, f = self.near, self.far
        if isinstance(z_e, torch.Tensor):
            zc = (f + n - 2.0 * n * f / z_e) / (f - n)
            return ((zc + 1.0) * 0.5).clamp(0.0, 1.0)
        z_e = np.asarray(z_e, dtype=np.float64)
        zc = (f + n - 2.0 * n * f / z_e) / (f - n)
        return np.clip((zc + 1.0) * 0.5, 0.0, 1.0)

    def to_dict(self) -> dict:
        return {
            "rows": self.rows,
            "cols": self.cols,
            "baseline": self.baseline,
            "fov_deg": self.fov_deg,
            "width": self.width,
            "height": self.height,
            "near": self.near,
            "far": self.far,
            "eye": list(self.eye),
            "target": list(self.target),
            "up": list(self.up),
            "convergence": self.convergence,
            "clip_depth": self.clip_depth,
        }

    @classmethod
    def from_dict(cls, d: dict) -> LightFieldCamera:
        d = dict(d)
        for k in ("eye", "target", "up"):
            d[k] = tuple(d[k])
        return cls(**d)

    @classmethod
    def looking_at_volume(
        cls, distance: float = 2.2, direction=(0.0, 0.0, 1.0), margin: float = 0.9, **kwargs
    ) -> LightFieldCamera:
        """A camera at ``distance`` from the origin along ``direction``, looking at the volume's centre, with
        near/far hugging the unit box (``distance ∓ margin``; the box's half-diagonal is ≤ √3/2 ≈ 0.87)."""
        dvec = _as_vec(direction, "direction")
        dvec = dvec / np.linalg.norm(dvec)
        eye = tuple(float(v) for v in dvec * distance)
        near = max(distance - margin, 1e-3)
        far = distance + margin
        kwargs.setdefault("up", (0.0, 1.0, 0.0) if abs(dvec[1]) < 0.99 else (0.0, 0.0, -1.0))
        return cls(eye=eye, target=(0.0, 0.0, 0.0), near=near, far=far, **kwargs)


def random_camera(
    rng: np.random.Generator,
    r_min: float = 1.8,
    r_max: float = 2.6,
    target_jitter: float = 0.05,
    up_jitter_deg: float = 180.0,
    clip_probability: float = 0.0,
    clip_range: tuple[float, float] = (0.2, 0.6),
    **kwargs,
) -> LightFieldCamera:
    """A camera at a uniformly random position between two radii around the volume (as the paper sampled).

    The eye is uniform in the spherical shell ``r_min ≤ |eye| ≤ r_max``; it looks at the centre plus a small
    random offset (``target_jitter`` world units); its up vector is rotated about the view axis by a random
    angle up to ``±up_jitter_deg``; with probability ``clip_probability`` a clipping plane (normal = view
    direction) cuts away a random fraction ``clip_range`` of the box depth in front of its centre. Near/far
    hug the unit box. Remaining keyword arguments go to :class:`LightFieldCamera`.
    """
    if not (0 < r_min <= r_max):
        raise ValueError(f"need 0 < r_min <= r_max; got {r_min}, {r_max}")
    v = rng.normal(size=3)
    v /= np.linalg.norm(v)
    radius = (rng.uniform(r_min**3, r_max**3)) ** (1.0 / 3.0)  # uniform in volume
    eye = v * radius
    target = rng.uniform(-target_jitter, target_jitter, size=3)
    fwd = target - eye
    fwd /= np.linalg.norm(fwd)
    # a random up vector perpendicular to the view direction
    helper = np.array([0.0, 1.0, 0.0]) if abs(fwd[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u0 = helper - fwd * (helper @ fwd)
    u0 /= np.linalg.norm(u0)
    r0 = np.cross(fwd, u0)
    ang = math.radians(rng.uniform(-up_jitter_deg, up_jitter_deg))
    up = math.cos(ang) * u0 + math.sin(ang) * r0
    dist = float(np.linalg.norm(target - eye))
    half = 0.8660254037844386  # half-diagonal of the unit box: it always lies within [dist − half, dist + half]
    near = max(dist - half - 0.02, 1e-3)
    far = dist + half + 0.02
    clip_depth = None
    if clip_probability > 0 and rng.uniform() < clip_probability:
        clip_depth = float(dist - rng.uniform(*clip_range) * half)
    return LightFieldCamera(
        eye=tuple(eye),
        target=tuple(target),
        up=tuple(up),
        near=near,
        far=far,
        clip_depth=clip_depth,
        **kwargs,
    )
