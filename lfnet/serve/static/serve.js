// The lfnet-serve page: orbit with a drag, zoom with the wheel, pick the view with the pointer, and paint the
// quilt frames the server streams (warp, then refined, then exact). Protocol: docs/serve.md.
// Hooks for tests and benchmarks: window.lfServe (ready, frames, view, setPose, setView, send, errors).
(function () {
  "use strict";
  const canvas = document.getElementById("lf");
  const ctx = canvas.getContext("2d");
  const statusLine = document.getElementById("status");
  const errorLine = document.getElementById("error");
  const st = { cfg: null, ws: null, view: 0, pose: null, bitmap: null, header: null, pending: null,
               seq: 0, inputs: new Map(), paintedId: 0, quilt: false, drag: null, preset: null };
  const api = window.lfServe = {
    ready: false, frames: [], errors: [],
    get view() { return st.view; }, get header() { return st.header; }, get pose() { return st.pose; },
    setPose: setPose, setView: setView, send: send,
  };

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
    send(Object.assign({ type: "camera", seq: nextSeq() }, st.pose));
  }
  function setView(i) {
    const grid = st.cfg;
    st.view = LFPick.viewIndex(grid, Math.floor(i / grid.cols), i % grid.cols);
    draw();
  }
  function sendTf() {
    const lo = Number(document.getElementById("win-lo").value), hi = Number(document.getElementById("win-hi").value);
    const a = Math.min(lo, hi), b = Math.max(lo, hi);
    document.getElementById("win-value").textContent = a.toFixed(2) + "–" + b.toFixed(2);
    if (a === 0 && b === 1) { send({ type: "tf", preset: st.preset, seq: nextSeq() }); return; }
    // the preset squeezed into the window [a, b] of intensities: opaque only where the window says
    const pts = st.cfg.presets[st.preset].map(function (p) { return [a + p[0] * (b - a), p[1], p[2], p[3], p[4]]; });
    send({ type: "tf", points: pts, seq: nextSeq() });
  }

  function fps() {
    const now = performance.now();
    let n = 0;
    for (let i = api.frames.length - 1; i >= 0 && now - api.frames[i].painted < 2000; i--) n += 1;
    return n / 2;
  }
  function showStatus() {
    const h = st.header;
    if (!h) return;
    const r = Math.floor(st.view / st.cfg.cols), c = st.view % st.cfg.cols;
    const ms = h.ms && h.ms.total !== undefined ? h.ms.total.toFixed(0) + " ms" : "–";
    let text = h.stage + " · synthesis " + ms + " · " + fps().toFixed(1) + " fps · view " + st.view +
      " (row " + r + ", col " + c + ")";
    if (h.recast_fraction !== undefined) text += " · re-cast " + (100 * h.recast_fraction).toFixed(1) + " %";
    statusLine.textContent = text;
    document.body.dataset.stage = h.stage;
    document.body.dataset.frames = String(api.frames.length);
  }
  function draw() {
    const h = st.header, bmp = st.bitmap;
    if (!h || !bmp) return;
    if (st.quilt) {  // the whole quilt, fitted to the window (a Looking Glass used as a monitor)
      canvas.width = window.innerWidth; canvas.height = window.innerHeight;
      const s = Math.min(canvas.width / bmp.width, canvas.height / bmp.height);
      const w = bmp.width * s, hh = bmp.height * s;
      ctx.fillStyle = "#000"; ctx.fillRect(0, 0, canvas.width, canvas.height);
      ctx.drawImage(bmp, (canvas.width - w) / 2, (canvas.height - hh) / 2, w, hh);
    } else {
      if (canvas.width !== h.width || canvas.height !== h.height) { canvas.width = h.width; canvas.height = h.height; }
      const t = LFPick.quiltTile(st.view, h.quilt.cols, h.width, h.height, bmp.height);
      ctx.drawImage(bmp, t.x, t.y, h.width, h.height, 0, 0, h.width, h.height);
    }
    showStatus();
  }
  function onFrame(header, blob) {
    createImageBitmap(blob).then(function (bmp) {
      if (header.id <= st.paintedId) { bmp.close(); return; }  // a newer frame is already on screen
      st.paintedId = header.id;
      if (st.bitmap) st.bitmap.close();
      st.bitmap = bmp; st.header = header;
      draw();
      const painted = performance.now();
      const input = header.seq !== null && header.seq !== undefined ? st.inputs.get(header.seq) : undefined;
      api.frames.push({ id: header.id, stage: header.stage, seq: header.seq, painted: painted,
                        latency: input === undefined ? null : painted - input, ms: header.ms,
                        camera: header.camera });
      if (api.frames.length > 5000) api.frames.shift();
      showStatus();
    });
  }
  function connect() {
    const ws = st.ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
    ws.binaryType = "blob";
    ws.onopen = function () { api.ready = true; statusLine.textContent = "connected; waiting for the first frame…"; };
    ws.onclose = function () { api.ready = false; statusLine.textContent = "disconnected (reload to reconnect)"; };
    ws.onmessage = function (ev) {
      if (typeof ev.data !== "string") {
        if (st.pending) onFrame(st.pending, ev.data);
        st.pending = null;
        return;
      }
      const m = JSON.parse(ev.data);
      if (m.type === "frame") st.pending = m;
      else if (m.type === "error") { api.errors.push(m.message); errorLine.textContent = m.message; }
    };
  }

  function setQuilt(on) {
    st.quilt = on;
    document.body.classList.toggle("quilt", on);
    document.getElementById("quilt").checked = on;
    if (!on) { canvas.width = st.cfg.width; canvas.height = st.cfg.height; }
    draw();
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
    sel.addEventListener("change", function () { if (sel.value) { st.preset = sel.value; sendTf(); } });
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
      if (e.key === "q" || e.key === "Q" || (e.key === "Escape" && st.quilt)) { setQuilt(!st.quilt); return; }
      const i = LFPick.keyView(st.cfg, st.view, e.key, st.cfg.ref);
      if (i !== null) { setView(i); e.preventDefault(); }
    });
    window.addEventListener("resize", function () { if (st.quilt) draw(); });
  }

  fetch("/config").then(function (r) { return r.json(); }).then(function (cfg) {
    st.cfg = cfg;
    st.pose = Object.assign({}, cfg.pose);
    st.view = cfg.ref[0] * cfg.cols + cfg.ref[1];
    canvas.width = cfg.width; canvas.height = cfg.height;
    controls(cfg);
    pointer();
    connect();
  });
})();
