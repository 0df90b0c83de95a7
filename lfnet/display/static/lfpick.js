// Picking a view of a light field from the pointer, the keys or a drag, and finding it in a quilt.
// Shared by viewer.html (inlined by lfnet.display.viewer) and the lfnet-serve page (served as /lfpick.js).
// Conventions (docs/conventions.md): view index i = row * cols + col, row 0 at the top, col 0 at the left;
// quilt tile k sits in quilt column k % quiltCols and quilt row floor(k / quiltCols) counted from the bottom.
(function (root) {
  "use strict";
  function clamp(v, lo, hi) { return Math.max(lo, Math.min(hi, v)); }
  // the view at (row, col), clamped into the grid
  function viewIndex(grid, row, col) {
    return clamp(row | 0, 0, grid.rows - 1) * grid.cols + clamp(col | 0, 0, grid.cols - 1);
  }
  // the view under a pointer at fractions (fx, fy) of the picture: the picture is cut into rows x cols cells
  function viewAt(grid, fx, fy) {
    return viewIndex(grid, Math.floor(clamp(fy, 0, 0.999999) * grid.rows),
                     Math.floor(clamp(fx, 0, 0.999999) * grid.cols));
  }
  // a drag of (dx, dy) pixels from startView: one grid step per (stepX, stepY) pixels
  function dragView(grid, startView, dx, dy, stepX, stepY) {
    const r0 = Math.floor(startView / grid.cols), c0 = startView % grid.cols;
    return viewIndex(grid, r0 + Math.round(dy / stepY), c0 + Math.round(dx / stepX));
  }
  // arrow keys move one step, Home goes to the reference view; null for any other key or a step off the grid
  function keyView(grid, view, key, ref) {
    const r = Math.floor(view / grid.cols), c = view % grid.cols;
    if (key === "ArrowLeft" && c > 0) return view - 1;
    if (key === "ArrowRight" && c < grid.cols - 1) return view + 1;
    if (key === "ArrowUp" && r > 0) return view - grid.cols;
    if (key === "ArrowDown" && r < grid.rows - 1) return view + grid.cols;
    if (key === "Home") return ref[0] * grid.cols + ref[1];
    return null;
  }
  // the top-left pixel of view k's tile in a quilt image of quiltHeight pixels
  function quiltTile(k, quiltCols, tileW, tileH, quiltHeight) {
    const up = Math.floor(k / quiltCols);
    return { x: (k % quiltCols) * tileW, y: quiltHeight - (up + 1) * tileH };
  }
  root.LFPick = { clamp: clamp, viewIndex: viewIndex, viewAt: viewAt, dragView: dragView, keyView: keyView,
                  quiltTile: quiltTile };
})(typeof window !== "undefined" ? window : this);
