"""Light-field layout helpers: input checks, angular remapping, grid mosaics, view offsets and quilts.

Convention (DESIGN §3, ``docs/conventions.md``):
    A light field is a tensor ``[B, V, C, H, W]`` (or ``[V, C, H, W]`` unbatched) with ``V = rows * cols``
    and view index ``i = row * cols + col``; row 0 is the top row of cameras, col 0 the leftmost column.
    The grid ``(rows, cols)`` travels with the tensor because ``V`` alone does not fix it. The reference
    view is ``(rows // 2, cols // 2)``.
"""

from __future__ import annotations

import torch

__all__ = [
    "angular_remap",
    "angular_unmap",
    "check_grid",
    "check_lightfield",
    "quilt",
    "quilt_filename",
    "reference_index",
    "reference_view",
    "view_offsets",
    "views_to_grid_image",
]


def check_grid(grid: tuple[int, int]) -> tuple[int, int]:
    """Validate a light-field grid and return it as ``(rows, cols)`` of Python ints.

    Raises:
        ValueError: unless ``grid`` is a pair of positive integers.

    >>> check_grid((3, 5))
    (3, 5)
    """
    try:
        rows, cols = (int(g) for g in grid)
        ok = all(float(g) == int(g) for g in grid)
    except (TypeError, ValueError):
        raise ValueError(f"grid must be a pair (rows, cols) of positive integers; got {grid!r}") from None
    if not ok or rows < 1 or cols < 1:
        raise ValueError(f"grid must be a pair (rows, cols) of positive integers; got {grid!r}")
    return rows, cols


def check_lightfield(
    lf: torch.Tensor, grid: tuple[int, int], *, batched: bool = True, name: str = "light field"
) -> tuple[int, int]:
    """Check that ``lf`` is a light field of the given grid; return ``(rows, cols)``.

    Args:
        lf: ``[B, V, C, H, W]`` when ``batched`` else ``[V, C, H, W]``.
        grid: ``(rows, cols)``; ``V`` must equal ``rows * cols``.
        batched: whether a leading batch axis is expected.
        name: how the tensor is called in error messages.

    Raises:
        ValueError: for a wrong number of dimensions or a view count that does not match the grid.
    """
    rows, cols = check_grid(grid)
    axes = "[B, V, C, H, W]" if batched else "[V, C, H, W]"
    ndim = 5 if batched else 4
    if not isinstance(lf, torch.Tensor) or lf.ndim != ndim:
        got = tuple(lf.shape) if isinstance(lf, torch.Tensor) else type(lf).__name__
        raise ValueError(f"{name} must be a {ndim}-D tensor {axes}; got shape {got}")
    v = lf.shape[1 if batched else 0]
    if v != rows * cols:
        raise ValueError(
            f"{name} has V={v} views but grid {rows}x{cols} expects V={rows * cols} (shape {tuple(lf.shape)})"
        )
    return rows, cols


def angular_remap(lf: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
    """Interleave the views of a light field into one image (Wang et al.'s angular remapping).

    Args:
        lf: ``[B, V, C, H, W]`` light field, ``V = rows * cols``.
        grid: ``(rows, cols)``.

    Returns:
        ``[B, C, rows * H, cols * W]``: every ``rows × cols`` block holds one pixel of every view, so a
        3×3 convolution sees the same pixel in neighbouring views.

    Convention:
        ``out[b, c, y * rows + r, x * cols + q] = lf[b, r * cols + q, c, y, x]`` — the top-left
        ``rows × cols`` pixels of the output are the top-left pixel of every view, laid out as the camera
        grid (view row ``r`` down, view col ``q`` across). This is *not* the mosaic of
        :func:`views_to_grid_image`, where each view stays contiguous.

    >>> lf = torch.arange(4.0).view(1, 4, 1, 1, 1)  # 2×2 grid, one pixel per view
    >>> angular_remap(lf, (2, 2))[0, 0]
    tensor([[0., 1.],
            [2., 3.]])
    """
    rows, cols = check_lightfield(lf, grid)
    b, _, c, h, w = lf.shape
    # [B, r, q, C, y, x] -> [B, C, y, r, x, q] so that (y, r) and (x, q) merge with r, q the fast index.
    return lf.reshape(b, rows, cols, c, h, w).permute(0, 3, 4, 1, 5, 2).reshape(b, c, h * rows, w * cols)


def angular_unmap(img: torch.Tensor, grid: tuple[int, int]) -> torch.Tensor:
    """Inverse of :func:`angular_remap`: ``[B, C, rows * H, cols * W]`` → ``[B, V, C, H, W]``.

    Raises:
        ValueError: when the image is not 4-D or its size is not a multiple of the grid.
    """
    rows, cols = check_grid(grid)
    if not isinstance(img, torch.Tensor) or img.ndim != 4:
        got = tuple(img.shape) if isinstance(img, torch.Tensor) else type(img).__name__
        raise ValueError(f"remapped image must be a 4-D tensor [B, C, rows*H, cols*W]; got shape {got}")
    b, c, hh, ww = img.shape
    if hh % rows or ww % cols:
        raise ValueError(
            f"remapped image of size {hh}x{ww} is not a multiple of the grid {rows}x{cols} "
            f"(expected [B, C, rows*H, cols*W])"
        )
    h, w = hh // rows, ww // cols
    return img.reshape(b, c, h, rows, w, cols).permute(0, 3, 5, 1, 2, 4).reshape(b, rows * cols, c, h, w)


def views_to_grid_image(lf: torch.Tensor, grid: tuple[int, int], pad: int = 0, pad_value: float = 0.0) -> torch.Tensor:
    """Tile the views as a mosaic laid out like the camera grid (row 0 at the top, col 0 at the left).

    Args:
        lf: ``[V, C, H, W]`` unbatched light field.
        grid: ``(rows, cols)``.
        pad: pixels of ``pad_value`` between neighbouring tiles (none around the border).
        pad_value: fill value of the padding.

    Returns:
        ``[C, rows * H + (rows - 1) * pad, cols * W + (cols - 1) * pad]``; view ``(r, q)``'s tile starts at
        ``(r * (H + pad), q * (W + pad))``.
    """
    rows, cols = check_lightfield(lf, grid, batched=False)
    if pad < 0:
        raise ValueError(f"pad must be non-negative; got {pad}")
    v, c, h, w = lf.shape
    out = lf.new_full((c, rows * h + (rows - 1) * pad, cols * w + (cols - 1) * pad), pad_value)
    for i in range(v):
        r, q = divmod(i, cols)
        y0, x0 = r * (h + pad), q * (w + pad)
        out[:, y0 : y0 + h, x0 : x0 + w] = lf[i]
    return out


def reference_index(grid: tuple[int, int]) -> tuple[int, int]:
    """The reference view ``(rows // 2, cols // 2)`` — (4, 4) for 8×8, (1, 2) for 3×5.

    >>> reference_index((8, 8))
    (4, 4)
    """
    rows, cols = check_grid(grid)
    return rows // 2, cols // 2


def reference_view(grid: tuple[int, int]) -> int:
    """The reference view's index ``row · cols + col`` (DESIGN §3) — 36 for 8×8.

    >>> reference_view((8, 8)), reference_view((3, 5))
    (36, 7)
    """
    r, c = reference_index(grid)
    return r * grid[1] + c


def view_offsets(
    grid: tuple[int, int],
    ref: tuple[int, int] | None = None,
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """Angular offset of every view from the reference, in grid steps.

    Args:
        grid: ``(rows, cols)``.
        ref: reference ``(row, col)``; default :func:`reference_index`.

    Returns:
        ``[V, 2]`` in view-index order; column 0 is ``Δcol = col − c_ref`` (positive to the right), column 1
        ``Δrow = row − r_ref`` (positive downwards). The backward warp samples the reference at
        ``(x + d·Δcol, y + d·Δrow)``.

    >>> view_offsets((1, 3)).tolist()
    [[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0]]
    """
    rows, cols = check_grid(grid)
    r_ref, c_ref = reference_index(grid) if ref is None else (int(ref[0]), int(ref[1]))
    if not (0 <= r_ref < rows and 0 <= c_ref < cols):
        raise ValueError(f"reference view {(r_ref, c_ref)} lies outside the grid {rows}x{cols}")
    row = torch.arange(rows, dtype=dtype, device=device).repeat_interleave(cols) - r_ref
    col = torch.arange(cols, dtype=dtype, device=device).repeat(rows) - c_ref
    return torch.stack([col, row], dim=1)


def quilt(
    lf: torch.Tensor,
    grid: tuple[int, int],
    quilt_cols: int,
    quilt_rows: int,
    size: tuple[int, int] | None = None,
) -> torch.Tensor:
    """Arrange the views as a Looking Glass quilt.

    Args:
        lf: ``[V, C, H, W]`` unbatched light field.
        grid: ``(rows, cols)`` of the light field (only used to check ``V``).
        quilt_cols: tiles across the quilt.
        quilt_rows: tiles up the quilt.
        size: optional ``(width, height)`` of the quilt canvas, at least ``(quilt_cols * W, quilt_rows * H)``
            — a device's quilt resolution (e.g. 4096 × 4096 for 5 × 9 tiles of 819 × 455); the spare pixels
            pad the top and the right, as Looking Glass documents, and are 0.

    Returns:
        ``[C, quilt_rows * H, quilt_cols * W]``, or ``[C, height, width]`` with ``size``.

    Convention:
        Quilt tile ``k`` shows light-field view ``k`` in lfnet's view-index order (``k = row * cols + col``,
        leftmost camera first within a row, top camera row first). Tile 0 is at the *bottom-left* of the quilt
        and ``k`` increases to the right, then upwards: tile ``k`` sits in quilt column ``k % quilt_cols`` and
        in quilt row ``k // quilt_cols`` counted from the bottom. For a single-row (horizontal-parallax) grid
        this is exactly the Looking Glass order (view 0 = leftmost camera); for a 2-D grid the camera rows
        are simply concatenated — reorder the views first if a display needs another order.

    Raises:
        ValueError: when ``V != quilt_cols * quilt_rows`` (the caller chooses a matching layout) or ``size``
            is smaller than the tiles.
    """
    check_lightfield(lf, grid, batched=False)
    if quilt_cols < 1 or quilt_rows < 1:
        raise ValueError(f"quilt layout must be positive; got {quilt_cols}x{quilt_rows}")
    v, c, h, w = lf.shape
    if v != quilt_cols * quilt_rows:
        raise ValueError(
            f"quilt {quilt_cols}x{quilt_rows} holds {quilt_cols * quilt_rows} views but the light field has "
            f"V={v}; choose quilt_cols * quilt_rows == V"
        )
    width, height = (quilt_cols * w, quilt_rows * h) if size is None else (int(size[0]), int(size[1]))
    if width < quilt_cols * w or height < quilt_rows * h:
        raise ValueError(
            f"quilt size {width}x{height} is smaller than {quilt_cols}x{quilt_rows} tiles of {w}x{h} "
            f"({quilt_cols * w}x{quilt_rows * h})"
        )
    out = lf.new_zeros((c, height, width))
    for k in range(v):
        qr_up, qc = divmod(k, quilt_cols)
        y0 = height - (qr_up + 1) * h  # quilt rows count from the bottom; spare rows stay at the top
        out[:, y0 : y0 + h, qc * w : (qc + 1) * w] = lf[k]
    return out


def quilt_filename(cols: int, rows: int, aspect: float) -> str:
    """File name Looking Glass software parses for the quilt layout and the aspect (width / height of a view).

    >>> quilt_filename(8, 8, 1.0)
    'quilt_qs8x8a1.png'
    >>> quilt_filename(5, 9, 0.75)
    'quilt_qs5x9a0.75.png'
    """
    return f"quilt_qs{cols}x{rows}a{aspect:.4g}.png"
