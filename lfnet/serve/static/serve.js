// The lfnet-serve page: orbit with a drag, zoom with the wheel, pick the view with the pointer. With WebGL2 the
// page warps (warp.js): the server sends reference frames (the reference view(s) and their disparity), the page
// warps the view under the pointer (or every view into the quilt) and, while a drag waits for the server,
// re-projects the last reference to the new pose at once. Refined and exact frames are quilts. Without WebGL2 (or
// with ?warp=server) the server warps and every frame is a quilt, painted on a 2-D canvas. Protocol: docs/serve.md.
// Hooks for tests and benchmarks: window.lfServe (ready, frames, view, setPose, setView, send, errors, mode,
// warper, hold, readView, reference).
(function () {
  "use strict";
  let canvas = document.getElementById("lf");
  const statusLine = document.getElementById("status");
  const stageLine = document.getElementById("stage");
  const progress = document.getElementById("progress");
  const errorLine = document.getElementById("error");
  const params = new URLSearchParams(location.search);
  const st = { cfg: null, ws: null, view: 0, pose: null, header: null, pending: null, seq: 0, inputs: new Map(),
               paintedId: 0, quilt: false, drag: null, preset: null, warper: null, ctx: null, bitmap: null,
               shown: null, quiltImage: null, dirty: false, previewSeq: 0, lastPreviewSeq: 0, tfPoints: null,
               layerWarp: null };
  const api = window.lfServe = {
    ready: false, frames: [], errors: [], hold: false, held: [], paintMs: [], paints: [],
    get view() { return st.view; }, get header() { return st.header; }, get pose() { return st.pose; },
    get mode() { return st.warper ? "client" : "server"; }, get warper() { return st.warper; },
    get cfg() { return st.cfg; },
    get reference() { return st.warper ? st.warper.reference : null; },
    setPose: setPose, setView: setView, send: send,
    // view v as the page warps it (method: "splat" | "backward" for layers; default: what the page would show)
    readView: function (v, method) { return b64(st.warper.readView(v, null, method)); },
    // the preview of the held reference at `pose` (view v), as the drag handler would paint it
    readPreview: function (pose, v) {
      const p = Object.assign({}, st.pose, pose);
      const cam = LFWarp.orbitCamera(st.cfg.camera, p, st.cfg.keep_cone, st.warper.reference.camera.focal_px);
      return b64(st.warper.readView(v, cam));
    },
    readInputs: function () {
      function halves(h) { return b64(new Uint8Array(h.buffer, h.byteOffset, h.byteLength)); }
      return st.warper.readInputs().map(function (r) {
        return { pos: r.pos, colors: r.colors.map(b64), disparities: r.disparities.map(halves),
                 spans: r.spans ? r.spans.map(halves) : null, count: r.count ? b64(r.count) : null, range: r.range };
      });
    },
    release: function () { api.hold = false; const h = api.held; api.held = []; h.forEach(function (m) { onMessage(m); }); },
  };

  function b64(bytes) {  // tests read pixels back through base64 text
    let s = "";
    for (let i = 0; i < bytes.length; i += 0x8000) s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
    return btoa(s);
  }

  // ------------------------------------------------------------------ input
  function send(msg) {
    if (st.ws && st.ws.readyState === WebSocket.OPEN) st.ws.send(JSON.stringify(msg));
  }
  function nextSeq() {
    st.seq += 1;
    st.inputs.set(st.seq, performance.now());
    if (st.inputs.size > 2000) st.inputs.delete(st.inputs.keys().next().value);
    return st.seq;
  }
  function setPose(p) {
    const lim = st.cfg.limits;
    st.pose = Object.assign({}, st.pose, p);
    st.pose.elevation = LFPick.clamp(st.pose.elevation, lim.elevation[0], lim.elevation[1]);
    st.pose.distance = LFPick.clamp(st.pose.distance, lim.distance[0], lim.distance[1]);
    const seq = nextSeq();
    send(Object.assign({ type: "camera", seq: seq }, st.pose));
    st.previewSeq = seq;  // the page paints this pose itself, at the next animation frame
    schedule();
  }
  function setView(i) {
    const grid = st.cfg;
    st.view = LFPick.viewIndex(grid, Math.floor(i / grid.cols), i % grid.cols);
    schedule();
  }

  // ------------------------------------------------------------------ painting
  function samePose(a, b) {
    if (!a || !b) return false;
    const az = ((a.azimuth - b.azimuth) % 360 + 540) % 360 - 180;
    return Math.abs(az) < 1e-6 && Math.abs(a.elevation - b.elevation) < 1e-6 && Math.abs(a.distance - b.distance) < 1e-9;
  }
  function schedule() {
    if (st.dirty) return;
    st.dirty = true;
    requestAnimationFrame(paint);
  }
  // a paint on screen; `page`: the page's own stages of it (ms): received (its last byte in), decode (payloads to
  // textures), paint (the warp or blit, its pixels done)
  function record(kind, header, seq, page) {
    const painted = performance.now();
    const input = seq !== null && seq !== undefined ? st.inputs.get(seq) : undefined;
    api.frames.push({ id: header ? header.id : null, stage: kind, seq: seq, painted: painted,
                      latency: input === undefined ? null : painted - input, ms: header ? header.ms : null,
                      camera: header ? header.camera : Object.assign({}, st.pose),
                      lod: header && header.lod ? header.lod.level : null, bytes: header ? header.bytes : null,
                      page: page || null, layerWarp: st.layerWarp });
    if (api.frames.length > 5000) api.frames.shift();
  }
  // one paint: the held content at the current pose, or (the pose moved past it) the preview
  function paint() {
    const t0 = performance.now();
    st.dirty = false;
    const shown = st.shown;
    if (!shown) return;
    let kind = shown.header.stage;
    if (st.warper) {
      const W = st.warper, q = st.quilt ? [shown.header.quilt.cols, shown.header.quilt.rows] : null;
      const moved = !samePose(st.pose, shown.header.camera);
      if (moved && W.reference) {
        // the new pose's depth model in the held reference's pixels (a drag frame may be smaller than a view)
        const cam = LFWarp.orbitCamera(st.cfg.camera, st.pose, st.cfg.keep_cone, W.reference.camera.focal_px);
        W.drawPreview(cam, st.view, q);
        kind = "preview";
      } else if (shown.kind === "quilt") {
        const h = shown.header;
        const t = LFPick.quiltTile(st.view, h.quilt.cols, h.width, h.height, shown.image.height);
        W.drawQuiltImage(q ? null : { x: t.x, y: t.y, w: h.width, h: h.height });
      } else {
        st.layerWarp = q ? W.drawQuilt(q[0], q[1]) : W.drawView(st.view);
        kind = "warp";
      }
      W.sync();  // the paint's time is taken once its pixels are done (a 1-pixel readPixels waits for the GPU)
      if (kind === "warp" && st.layerWarp === "splat") W.noteSplatTime(performance.now() - t0);
      if (kind === "warp") kind = shown.header.stage;
    } else {
      draw2d(shown);
    }
    layout();
    api.paints.push({ kind: kind, ms: performance.now() - t0, layerWarp: st.layerWarp });
    if (api.paints.length > 1000) api.paints.shift();
    if (kind === "preview" && st.previewSeq !== st.lastPreviewSeq) {
      st.lastPreviewSeq = st.previewSeq;
      record("preview", null, st.previewSeq);
    }
    if (shown.fresh) {  // a new frame on screen (re-projected to the pose when the user has moved on)
      shown.fresh = false;
      const input = st.inputs.get(shown.header.seq);
      record(shown.header.stage, shown.header, shown.header.seq, {
        received: shown.received !== undefined && input !== undefined ? shown.received - input : null,
        decode: shown.decodeMs === undefined ? null : shown.decodeMs, paint: performance.now() - t0 });
    }
    showStatus(kind);
    api.paintMs.push(performance.now() - t0);
    if (api.paintMs.length > 1000) api.paintMs.shift();
  }
  function draw2d(shown) {
    const h = shown.header, bmp = shown.image;
    const ctx = st.ctx;
    if (st.quilt) {
      if (canvas.width !== bmp.width || canvas.height !== bmp.height) { canvas.width = bmp.width; canvas.height = bmp.height; }
      ctx.drawImage(bmp, 0, 0);
    } else {
      if (canvas.width !== h.width || canvas.height !== h.height) { canvas.width = h.width; canvas.height = h.height; }
      const t = LFPick.quiltTile(st.view, h.quilt.cols, h.width, h.height, bmp.height);
      ctx.drawImage(bmp, t.x, t.y, h.width, h.height, 0, 0, h.width, h.height);
    }
  }
  // the picture fills its area and keeps its aspect (the whole quilt in quilt mode)
  function layout() {
    const area = document.getElementById("view");
    const aw = area.clientWidth, ah = area.clientHeight;
    if (!canvas.width || !aw || !ah) return;
    const s = Math.min(aw / canvas.width, ah / canvas.height);
    canvas.style.width = Math.floor(canvas.width * s) + "px";
    canvas.style.height = Math.floor(canvas.height * s) + "px";
  }

  function fps() {
    const now = performance.now();
    let n = 0;
    for (let i = api.frames.length - 1; i >= 0 && now - api.frames[i].painted < 2000; i--) {
      if (api.frames[i].stage !== "preview") n += 1;
    }
    return n / 2;
  }
  // what the picture is: who warped it and how (the layered warp's method), from how many references and layers
  function warpText(kind, h) {
    if (h.stage === "exact" && kind !== "preview") return "ray-cast every view";  // no warp, no layers
    const refs = h.reference_views ? h.reference_views.length : h.references;
    const K = h.layers || 1;
    let who;
    if (kind === "preview") who = "page re-projection";
    else if (h.stage === "reference") {
      const m = st.layerWarp || "backward";
      who = "page warp: " + m;
      const views = st.quilt ? Array.from({ length: st.cfg.rows * st.cfg.cols }, function (_, v) { return v; }) : [st.view];
      const per = st.warper ? st.warper.splatEstimate(views) : null;
      if (K > 1 && m === "backward" && per !== null) who += " (the splat would take " + per.toFixed(0) + " ms)";
      document.body.dataset.layerWarp = m;
    } else {
      who = "server warp" + (h.layer_warp ? ": " + h.layer_warp : "");
    }
    let text = who;
    if (refs) text += " · " + refs + (refs === 1 ? " reference" : " references");
    text += " · " + K + (K === 1 ? " layer" : " layers");
    return text;
  }
  function showStatus(kind) {
    const h = st.header;
    if (!h) return;
    const r = Math.floor(st.view / st.cfg.cols), c = st.view % st.cfg.cols;
    const ms = h.ms && h.ms.total !== undefined ? h.ms.total.toFixed(0) + " ms" : "–";
    const stage = kind === "preview" ? "preview" : h.stage + (h.lod && h.lod.level === "drag" ? " (drag)" : "");
    let text = stage + " · " + warpText(kind, h) + " · synthesis " + ms + " · " + fps().toFixed(1) + " fps · view " +
      st.view + " (row " + r + ", col " + c + ")";
    if (h.recast_fraction !== undefined) text += " · re-cast " + (100 * h.recast_fraction).toFixed(1) + " %";
    if (h.bytes) text += " · " + (h.bytes / 1024).toFixed(0) + " KiB";
    if (h.level !== undefined) {  // an OME-Zarr pyramid's level this frame was made from (and its region in view)
      text += " · level " + h.level + (h.region ? " (region " + h.region.map((r) => r[1] - r[0]).join("×") + ")" : "");
    }
    if (h.check && h.check.psnr !== null && h.check.psnr !== undefined) {
      // how far from the exact light field, checked against sampled exact rays (DESIGN §8)
      text += " · checked " + h.check.psnr.toFixed(1) + " dB (95 %: " + h.check.low.toFixed(1) + "–" +
        h.check.high.toFixed(1) + ", " + h.check.rays + " rays)";
      document.body.dataset.check = h.check.psnr.toFixed(2);
    } else if (h.predicted) {  // predicted by the server (DESIGN §7)
      const p = h.predicted.exact ? "exact" : "predicted " + h.predicted.psnr.toFixed(1) + " dB";
      text += " · " + p;
      document.body.dataset.predicted = h.predicted.exact ? "exact" : h.predicted.psnr.toFixed(2);
    }
    statusLine.textContent = text;
    stageLine.dataset.stage = kind === "preview" ? "preview" : h.stage;
    stageLine.textContent = stage;
    document.body.dataset.stage = h.stage;
    document.body.dataset.frames = String(api.frames.length);
  }

  // ------------------------------------------------------------------ frames
  function accept(header, content) {
    if (header.id <= st.paintedId) return false;  // a newer frame is already held
    st.paintedId = header.id;
    st.header = header;
    if (st.shown && st.shown.image && st.shown.image !== content.image && st.shown.image.close) st.shown.image.close();
    st.shown = Object.assign({ header: header, fresh: true }, content);
    if (header.stage !== "exact") progress.value = 0;
    else progress.value = 1;
    schedule();
    return true;
  }
  function onQuilt(header, blob, received) {
    createImageBitmap(blob).then(function (bmp) {
      if (header.id <= st.paintedId) { bmp.close(); return; }
      if (st.warper) st.warper.setQuiltImage(bmp);
      accept(header, { kind: "quilt", image: bmp, received: received, decodeMs: performance.now() - received });
    });
  }
  function onReference(header, blobs, received) {
    LFWarp.decodeReference(header, blobs).then(function (ref) {
      if (header.id <= st.paintedId) return;
      st.warper.setReference(ref);
      ref.refs.forEach(function (r) { r.colors.forEach(function (b) { if (b.close) b.close(); }); });
      accept(header, { kind: "reference", received: received, decodeMs: performance.now() - received });
    }).catch(function (e) { api.errors.push(String(e)); errorLine.textContent = String(e); });
  }
  function onMessage(ev) {
    if (api.hold) { api.held.push(ev); return; }  // tests: the server's answers wait, the page keeps painting
    if (typeof ev.data !== "string") {
      const p = st.pending;
      if (!p) return;
      p.blobs.push(ev.data);
      if (p.blobs.length === p.need) {
        st.pending = null;
        const received = performance.now();
        if (p.header.stage === "reference") onReference(p.header, p.blobs, received);
        else onQuilt(p.header, p.blobs[0], received);
      }
      return;
    }
    const m = JSON.parse(ev.data);
    if (m.type === "frame") {
      st.pending = { header: m, blobs: [], need: m.stage === "reference" ? m.payloads.length : 1 };
    } else if (m.type === "progress") {
      progress.value = m.done / m.total;
      stageLine.textContent = m.stage + " " + Math.floor(100 * m.done / m.total) + " %";
    } else if (m.type === "error") {
      api.errors.push(m.message); errorLine.textContent = m.message;
    }
  }
  function connect() {
    const q = st.warper ? "?warp=client" : "";
    const ws = st.ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws" + q);
    ws.binaryType = "blob";
    ws.onopen = function () { api.ready = true; statusLine.textContent = "connected; waiting for the first frame…"; };
    ws.onclose = function () { api.ready = false; statusLine.textContent = "disconnected (reload to reconnect)"; };
    ws.onmessage = onMessage;
  }

  // ------------------------------------------------------------------ controls
  function setQuilt(on) {
    st.quilt = on;
    document.body.classList.toggle("quilt", on);
    document.getElementById("quilt").checked = on;
    schedule();
  }
  function sendPoints(pts) { send({ type: "tf", points: pts, seq: nextSeq() }); }
  function sendTf() {
    const lo = Number(document.getElementById("win-lo").value), hi = Number(document.getElementById("win-hi").value);
    const a = Math.min(lo, hi), b = Math.max(lo, hi);
    document.getElementById("win-value").textContent = a.toFixed(2) + "–" + b.toFixed(2);
    const base = st.tfPoints || st.cfg.presets[st.preset];
    if (a === 0 && b === 1 && !st.tfPoints) { send({ type: "tf", preset: st.preset, seq: nextSeq() }); return; }
    // the TF squeezed into the window [a, b] of intensities: opaque only where the window says
    sendPoints(base.map(function (p) { return [a + p[0] * (b - a), p[1], p[2], p[3], p[4]]; }));
  }
  function controls(cfg) {
    const sel = document.getElementById("preset");
    Object.keys(cfg.presets).forEach(function (name) {
      const o = document.createElement("option"); o.value = o.textContent = name; sel.appendChild(o);
    });
    if (!(cfg.tf in cfg.presets)) {
      const o = document.createElement("option"); o.value = ""; o.textContent = cfg.tf || "configured"; sel.prepend(o);
    }
    sel.value = cfg.tf in cfg.presets ? cfg.tf : "";
    st.preset = sel.value || Object.keys(cfg.presets)[0];
    sel.addEventListener("change", function () {
      if (!sel.value) return;
      st.preset = sel.value; st.tfPoints = null;
      if (window.LFTfEditor) editor.set(cfg.presets[st.preset]);
      sendTf();
    });
    ["win-lo", "win-hi"].forEach(function (id) { document.getElementById(id).addEventListener("change", sendTf); });
    const recast = document.getElementById("recast"), layers = document.getElementById("layers");
    recast.value = String(cfg.settings.recast); layers.value = String(cfg.settings.layers);
    recast.addEventListener("change", function () {
      send({ type: "settings", recast: recast.value === "auto" ? "auto" : Number(recast.value), seq: nextSeq() });
    });
    layers.addEventListener("change", function () {
      send({ type: "settings", layers: Number(layers.value), seq: nextSeq() });
    });
    const refs = document.getElementById("references");
    refs.value = String(cfg.settings.references);
    refs.addEventListener("change", function () {
      send({ type: "settings", references: refs.value === "auto" ? "auto" : Number(refs.value), seq: nextSeq() });
    });
    const exact = document.getElementById("exact");
    exact.checked = cfg.settings.exact;
    exact.addEventListener("change", function () { send({ type: "settings", exact: exact.checked, seq: nextSeq() }); });
    document.getElementById("quilt").addEventListener("change", function (e) { setQuilt(e.target.checked); });
  }
  let editor = null;
  function tfEditor(cfg) {
    if (!window.LFTfEditor) return;
    editor = LFTfEditor.create(document.getElementById("tf-editor"), cfg.histogram || [], function (pts) {
      st.tfPoints = pts;
      document.getElementById("win-lo").value = 0; document.getElementById("win-hi").value = 1;
      document.getElementById("win-value").textContent = "0.00–1.00";
      sendPoints(pts);
    });
    editor.set(cfg.presets[st.preset] || cfg.presets[Object.keys(cfg.presets)[0]]);
    api.tfEditor = editor;
  }
  function pointer() {
    canvas.addEventListener("pointerdown", function (e) {
      st.drag = { x: e.clientX, y: e.clientY, pose: Object.assign({}, st.pose) };
      canvas.setPointerCapture(e.pointerId);
      canvas.classList.add("dragging");
      canvas.focus();
      e.preventDefault();
    });
    canvas.addEventListener("pointermove", function (e) {
      if (st.drag) {  // grab and turn: dragging right turns the volume right (the camera orbits left)
        const d = st.drag;
        setPose({ azimuth: d.pose.azimuth - 0.4 * (e.clientX - d.x), elevation: d.pose.elevation + 0.4 * (e.clientY - d.y) });
        return;
      }
      if (st.quilt) return;
      const rect = canvas.getBoundingClientRect();
      const i = LFPick.viewAt(st.cfg, (e.clientX - rect.left) / rect.width, (e.clientY - rect.top) / rect.height);
      if (i !== st.view) setView(i);
    });
    function end() { st.drag = null; canvas.classList.remove("dragging"); }
    canvas.addEventListener("pointerup", end);
    canvas.addEventListener("pointercancel", end);
    canvas.addEventListener("wheel", function (e) {
      setPose({ distance: st.pose.distance * Math.exp(0.001 * e.deltaY) });
      e.preventDefault();
    }, { passive: false });
    window.addEventListener("keydown", function (e) {
      if (e.target && e.target.tagName === "INPUT" && e.target.type !== "checkbox") return;
      if (e.key === "q" || e.key === "Q" || (e.key === "Escape" && st.quilt)) { setQuilt(!st.quilt); return; }
      const i = LFPick.keyView(st.cfg, st.view, e.key, st.cfg.ref);
      if (i !== null) { setView(i); e.preventDefault(); }
    });
    window.addEventListener("resize", layout);
  }

  fetch("/config").then(function (r) { return r.json(); }).then(function (cfg) {
    st.cfg = cfg;
    st.pose = Object.assign({}, cfg.pose);
    st.view = cfg.ref[0] * cfg.cols + cfg.ref[1];
    canvas.width = cfg.width; canvas.height = cfg.height;
    if (params.get("warp") !== "server" && window.LFWarp) {
      try {
        st.warper = LFWarp.create(canvas);
      } catch (e) {  // WebGL2 without what the warp needs: a fresh canvas (this one holds a WebGL2 context) in 2-D
        api.errors.push("WebGL2: " + e.message);
        errorLine.textContent = "the page's warp is unavailable (" + e.message.split("\n")[0] + "): the server warps";
        st.warper = null;
        const fresh = canvas.cloneNode(false);
        canvas.replaceWith(fresh);
        canvas = fresh;
      }
    }
    if (!st.warper) st.ctx = canvas.getContext("2d");
    document.body.dataset.warp = st.warper ? "client" : "server";
    api.renderer = st.warper ? st.warper.renderer : null;
    controls(cfg);
    tfEditor(cfg);
    pointer();
    layout();
    connect();
  });
})();
