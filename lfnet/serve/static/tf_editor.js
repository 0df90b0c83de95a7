// The transfer-function editor of the lfnet-serve page: the volume's intensity histogram (log counts) with the
// TF's control points over it, x = intensity, y = opacity. Drag a point to move it (it stays between its
// neighbours); double-click empty space to add a point (the colour there); shift-click or right-click a point to
// remove it (two points stay at least); click a point and pick its colour. Every change calls onChange(points),
// points as [[x, r, g, b, a], ...] ascending in x, the tf message's form.
(function (root) {
  "use strict";
  const R = 6;  // a point's radius in canvas pixels

  function create(canvas, histogram, onChange) {
    const ctx = canvas.getContext("2d");
    const colour = document.getElementById(canvas.dataset.colour || "tf-colour");
    const st = { pts: [], sel: -1, drag: -1, moved: false };
    const hist = histogram.map(function (c) { return Math.log1p(c); });
    const hmax = Math.max(1e-9, ...hist);

    function px(p) { return [p[0] * (canvas.width - 2 * R) + R, (1 - p[4]) * (canvas.height - 2 * R) + R]; }
    function hex(p) {
      return "#" + [1, 2, 3].map(function (i) { return Math.round(255 * p[i]).toString(16).padStart(2, "0"); }).join("");
    }
    function draw() {
      const w = canvas.width, h = canvas.height;
      ctx.fillStyle = "#1b1b1b"; ctx.fillRect(0, 0, w, h);
      ctx.fillStyle = "#555";
      const bw = (w - 2 * R) / Math.max(1, hist.length);
      hist.forEach(function (c, i) {
        const bh = (h - 2 * R) * c / hmax;
        ctx.fillRect(R + i * bw, h - R - bh, Math.max(1, bw - 0.5), bh);
      });
      ctx.strokeStyle = "#eee"; ctx.lineWidth = 1.5;
      ctx.beginPath();
      st.pts.forEach(function (p, i) { const q = px(p); if (i) ctx.lineTo(q[0], q[1]); else ctx.moveTo(q[0], q[1]); });
      ctx.stroke();
      st.pts.forEach(function (p, i) {
        const q = px(p);
        ctx.beginPath(); ctx.arc(q[0], q[1], R, 0, 2 * Math.PI);
        ctx.fillStyle = hex(p); ctx.fill();
        ctx.strokeStyle = i === st.sel ? "#ff0" : "#000"; ctx.lineWidth = i === st.sel ? 2 : 1; ctx.stroke();
      });
    }
    function at(e) {
      const r = canvas.getBoundingClientRect();
      const x = (e.clientX - r.left) * canvas.width / r.width, y = (e.clientY - r.top) * canvas.height / r.height;
      return [x, y, LFPick.clamp((x - R) / (canvas.width - 2 * R), 0, 1), LFPick.clamp(1 - (y - R) / (canvas.height - 2 * R), 0, 1)];
    }
    function hit(x, y) {
      for (let i = st.pts.length - 1; i >= 0; i--) {
        const q = px(st.pts[i]);
        if (Math.hypot(q[0] - x, q[1] - y) <= R + 2) return i;
      }
      return -1;
    }
    // the colour of the piecewise-linear TF at x (a new point takes it)
    function sample(x) {
      const p = st.pts;
      if (x <= p[0][0]) return p[0].slice(1, 4);
      for (let i = 1; i < p.length; i++) {
        if (x <= p[i][0]) {
          const t = (x - p[i - 1][0]) / Math.max(1e-9, p[i][0] - p[i - 1][0]);
          return [1, 2, 3].map(function (c) { return p[i - 1][c] + t * (p[i][c] - p[i - 1][c]); });
        }
      }
      return p[p.length - 1].slice(1, 4);
    }
    function changed() { draw(); onChange(st.pts.map(function (p) { return p.slice(); })); }
    function select(i) {
      st.sel = i;
      if (colour && i >= 0) colour.value = hex(st.pts[i]);
      draw();
    }

    canvas.addEventListener("pointerdown", function (e) {
      const a = at(e), i = hit(a[0], a[1]);
      if (i >= 0 && (e.shiftKey || e.button === 2)) {
        if (st.pts.length > 2) { st.pts.splice(i, 1); select(-1); changed(); }
        e.preventDefault();
        return;
      }
      if (i >= 0) { st.drag = i; st.moved = false; select(i); canvas.setPointerCapture(e.pointerId); }
    });
    canvas.addEventListener("pointermove", function (e) {
      if (st.drag < 0) return;
      const a = at(e), i = st.drag, p = st.pts;
      const lo = i > 0 ? p[i - 1][0] : 0, hi = i < p.length - 1 ? p[i + 1][0] : 1;
      p[i][0] = LFPick.clamp(a[2], lo, hi);
      p[i][4] = a[3];
      st.moved = true;
      draw();
    });
    canvas.addEventListener("pointerup", function () {
      if (st.drag >= 0 && st.moved) changed();
      st.drag = -1;
    });
    canvas.addEventListener("dblclick", function (e) {
      const a = at(e);
      if (hit(a[0], a[1]) >= 0) return;
      const c = sample(a[2]);
      let j = st.pts.findIndex(function (p) { return p[0] > a[2]; });
      if (j < 0) j = st.pts.length;
      st.pts.splice(j, 0, [a[2], c[0], c[1], c[2], a[3]]);
      select(j);
      changed();
    });
    canvas.addEventListener("contextmenu", function (e) { e.preventDefault(); });
    if (colour) {
      colour.addEventListener("change", function () {
        if (st.sel < 0) return;
        const v = colour.value;
        for (let c = 0; c < 3; c++) st.pts[st.sel][1 + c] = parseInt(v.substr(1 + 2 * c, 2), 16) / 255;
        changed();
      });
    }
    return {
      set: function (points) { st.pts = points.map(function (p) { return p.slice(); }); st.sel = -1; draw(); },
      get points() { return st.pts.map(function (p) { return p.slice(); }); },
      movePoint: function (i, x, a) { st.pts[i][0] = x; st.pts[i][4] = a; changed(); },
    };
  }
  root.LFTfEditor = { create: create };
})(typeof window !== "undefined" ? window : this);
