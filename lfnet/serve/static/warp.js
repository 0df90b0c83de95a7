// The page's warp (issue #29): lfnet.synthesis.warp's backward warp as a WebGL2 fragment shader, the layered
// warp's backward method for layers, the nearest reference for several references, and the preview that
// re-projects the last reference to a new pose (a fixed-point search, holes in the background colour) while the
// server casts the next one. Plain WebGL2, no library.
//
// Conventions (docs/conventions.md): pixel (x, y) is an index, y from the top; view (row, col) reads the
// reference at (x + d·(col − c_ref), y + d·(row − r_ref)), d the reference disparity read at the novel pixel
// and then refineSteps times at the estimate (the fixed point x_ref = x + d(x_ref)·Δ), every read bilinear from
// four texelFetch taps (the same arithmetic as the CPU kernel, not the GPU's 8-bit filtering weights), and
// every coordinate clamped to [0, W − 1] × [0, H − 1] (the border is stretched).
(function (root) {
  "use strict";

  const FULLSCREEN_VS = `#version 300 es
void main() {
  vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
  gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}`;

  // what the warps share: the bilinear read (four texelFetch taps) and the backward read of a pixel's own layer k
  const WARP_COMMON = `#version 300 es
precision highp float;
precision highp int;
precision highp sampler2DArray;
precision highp usampler2D;
uniform sampler2DArray uColor;  // RGBA8: colour (K = 1) or premultiplied colour and opacity (layers)
uniform sampler2DArray uDisp;   // R16F: the disparity each layer is warped by
uniform vec2 uShift;            // (col − c_ref, row − r_ref) of the view from its reference
uniform ivec2 uSize;            // W, H
uniform ivec2 uOrigin;          // the view's viewport origin in the framebuffer
uniform int uLayers;
uniform int uSteps;
uniform vec3 uBackground;
out vec4 outColor;

vec4 tap(int which, int k, ivec2 p) {
  return which == 0 ? texelFetch(uColor, ivec3(p, k), 0) : texelFetch(uDisp, ivec3(p, k), 0);
}
// bilinear at s, already inside [0, W − 1] × [0, H − 1]; x0 = floor(s) (on the last column the weight is 0)
vec4 bilinear(int which, int k, vec2 s) {
  ivec2 p0 = ivec2(s);
  vec2 f = s - vec2(p0);
  ivec2 p1 = min(p0 + 1, uSize - 1);
  vec4 a = tap(which, k, p0), b = tap(which, k, ivec2(p1.x, p0.y));
  vec4 c = tap(which, k, ivec2(p0.x, p1.y)), d = tap(which, k, p1);
  vec4 top = a + (b - a) * f.x;
  vec4 bot = c + (d - c) * f.x;
  return top + (bot - top) * f.y;
}
// where pixel p reads layer k: (s, the disparity that placed the read)
vec3 readAt(int k, ivec2 p, vec2 shift, int steps) {
  vec2 hi = vec2(uSize - 1);
  vec2 x = vec2(p);
  float d = texelFetch(uDisp, ivec3(p, k), 0).r;
  vec2 s = clamp(x + d * shift, vec2(0.0), hi);
  for (int i = 0; i < 64; i++) {
    if (i >= steps) break;
    d = bilinear(1, k, s).r;
    s = clamp(x + d * shift, vec2(0.0), hi);
  }
  return vec3(s, d);
}
// the backward layered warp at p from its layers 0..n−1: every layer read at its own place, composited in the
// order of the disparity that placed it (front, the largest, first; equal keys keep the layer order) → (rgb, T)
vec4 backwardLayers(ivec2 p, int n, vec2 shift, int steps) {
  float keys[8];
  vec4 vals[8];
  for (int k = 0; k < 8; k++) {
    if (k >= n) break;
    vec3 r = readAt(k, p, shift, steps);
    vec4 v = bilinear(0, k, r.xy);
    int j = k;
    while (j > 0 && keys[j - 1] < r.z) { keys[j] = keys[j - 1]; vals[j] = vals[j - 1]; j--; }
    keys[j] = r.z;
    vals[j] = v;
  }
  vec3 c = vec3(0.0);
  float t = 1.0;
  for (int k = 0; k < 8; k++) {
    if (k >= n) break;
    c += t * vals[k].rgb;
    t *= 1.0 - vals[k].a;
  }
  return vec4(c, t);
}
`;

  // one view of the light field from one reference's K layers (K = 1: the single-depth warp; layers: the
  // layered warp's backward method, every slot read)
  const WARP_FS = WARP_COMMON + `
uniform bool uLayered;
void main() {
  ivec2 f = ivec2(gl_FragCoord.xy) - uOrigin;
  ivec2 p = ivec2(f.x, uSize.y - 1 - f.y);
  if (!uLayered) {
    vec3 r = readAt(0, p, uShift, uSteps);
    outColor = vec4(bilinear(0, 0, r.xy).rgb, 1.0);
    return;
  }
  vec4 ct = backwardLayers(p, uLayers, uShift, uSteps);
  outColor = vec4(clamp(ct.rgb + ct.a * uBackground, 0.0, 1.0), 1.0);
}`;

  // the layered warp's splat (lfnet.synthesis.layer_kernels.splat_kernel) as a gather: every layer of every
  // reference pixel s lands at s − d·Δ and adds to the 2×2 pixels around it; this pixel collects the fragments that
  // land on it, visiting their sources in the kernel's order (rows, columns, layers), so that its list of surfaces
  // grows exactly as the kernel's does: a fragment joins the entry nearest in disparity whose span (widened by
  // uMerge) overlaps its own and that no other layer of its ray went into, else opens one, else (the list full)
  // replaces the farthest when nearer. The entries, each at the coverage its weights reach, are composited front
  // first. A pixel nothing lands on reads its own layers backwards (refined), or shows the background when its
  // own ray met nothing. Sources are looked for only where they can land: rows within the reference's disparity
  // range (uRange) times the shift, and per row the columns that range allows.
  // (compiled per layer count K: its lists and loops sized K, which SwiftShader runs much faster than 8)
  const SPLAT_FS = (K) => WARP_COMMON.replace("out vec4 outColor;", "out vec4 outColor;\nconst int KMAX = " + K + ";") + `
uniform sampler2DArray uSpan;   // R16F: layer k's disparity at its far end (slice 2k) and near end (2k + 1)
uniform usampler2D uCount;      // R8UI: the layers each reference pixel holds
uniform vec2 uRange;            // the lowest and highest disparity of a used layer
uniform float uMerge;
void main() {
  ivec2 f = ivec2(gl_FragCoord.xy) - uOrigin;
  ivec2 p = ivec2(f.x, uSize.y - 1 - f.y);
  int own = int(texelFetch(uCount, p, 0).r);
  if (uShift == vec2(0.0)) {  // the reference view: its own layers, exactly
    vec4 ct = backwardLayers(p, max(own, 1), uShift, 0);
    outColor = vec4(clamp(ct.rgb + ct.a * uBackground, 0.0, 1.0), 1.0);
    return;
  }
  float ew[KMAX], ed[KMAX], elo[KMAX], ehi[KMAX];
  vec4 ec[KMAX];
  int es[KMAX];
  int n = 0;
  float dc = uShift.x, dr = uShift.y, xf = float(p.x), yf = float(p.y);
  float ay = dr * uRange.x, by = dr * uRange.y;
  int sy0 = max(0, int(floor(yf - 1.0 + min(ay, by))));
  int sy1 = min(uSize.y - 1, int(ceil(yf + 1.0 + max(ay, by))));
  for (int sy = sy0; sy <= sy1; sy++) {
    float dl = uRange.x, dh = uRange.y;
    if (dr != 0.0) {  // the disparities whose landing row lies within one of this pixel's
      float t0 = (float(sy) - yf - 1.0) / dr, t1 = (float(sy) - yf + 1.0) / dr;
      dl = max(dl, min(t0, t1) - 1e-4);
      dh = min(dh, max(t0, t1) + 1e-4);
      if (dl > dh) continue;
    }
    float c0 = dc * dl, c1 = dc * dh;
    int sx0 = max(0, int(floor(xf - 1.0 + min(c0, c1))));
    int sx1 = min(uSize.x - 1, int(ceil(xf + 1.0 + max(c0, c1))));
    for (int sx = sx0; sx <= sx1; sx++) {
      ivec2 s = ivec2(sx, sy);
      int cs = int(texelFetch(uCount, s, 0).r);
      int src = sy * uSize.x + sx;
      for (int k = 0; k < KMAX; k++) {
        if (k >= cs) break;
        float d = texelFetch(uDisp, ivec3(s, k), 0).r;
        float tx = float(sx) - d * dc, ty = float(sy) - d * dr;
        // the kernel's floor: truncation of a shifted value (the same float arithmetic, the same landing)
        int x0 = int(tx + 4096.0) - 4096, y0 = int(ty + 4096.0) - 4096;
        float fx = tx - float(x0), fy = ty - float(y0);
        float wx = x0 == p.x ? 1.0 - fx : (x0 + 1 == p.x ? fx : 0.0);
        float wy = y0 == p.y ? 1.0 - fy : (y0 + 1 == p.y ? fy : 0.0);
        float w = wx * wy;
        if (!(w > 1e-6)) continue;
        float lo = min(texelFetch(uSpan, ivec3(s, 2 * k), 0).r, d);
        float hi = max(texelFetch(uSpan, ivec3(s, 2 * k + 1), 0).r, d);
        int best = -1, far = 0;
        float gap = 3.0e38;
        for (int e = 0; e < KMAX; e++) {
          if (e >= n) break;
          float m = ed[e];
          if (es[e] != src && lo <= ehi[e] + uMerge && hi >= elo[e] - uMerge) {
            float g = abs(m - d);
            if (g < gap) { gap = g; best = e; }
          }
          if (m < ed[far]) far = e;
        }
        if (best < 0) {
          if (n < uLayers) { best = n; n++; }
          else if (d > ed[far]) best = far;
          else continue;
          ew[best] = 0.0; ec[best] = vec4(0.0); ed[best] = d; elo[best] = lo; ehi[best] = hi;
        }
        float ws = ew[best] + w;
        ew[best] = ws;
        ec[best] += w * texelFetch(uColor, ivec3(s, k), 0);
        ed[best] += (w / ws) * (d - ed[best]);
        elo[best] = min(elo[best], lo);
        ehi[best] = max(ehi[best], hi);
        es[best] = src;
      }
    }
  }
  vec3 c = vec3(0.0);
  float t = 1.0;
  if (n == 0) {  // a disocclusion: its own layers read backwards, or the background where its ray met nothing
    if (own > 0) {
      vec4 ct = backwardLayers(p, own, uShift, uSteps);
      c = ct.rgb;
      t = ct.a;
    }
  } else {
    float keys[KMAX];
    vec4 vals[KMAX];
    for (int e = 0; e < KMAX; e++) {
      if (e >= n) break;
      float cov = min(ew[e], 1.0) / ew[e];  // the average, at the coverage its weights reach
      int j = e;
      while (j > 0 && keys[j - 1] < ed[e]) { keys[j] = keys[j - 1]; vals[j] = vals[j - 1]; j--; }
      keys[j] = ed[e];
      vals[j] = ec[e] * cov;
    }
    for (int e = 0; e < KMAX; e++) {
      if (e >= n) break;
      c += t * vals[e].rgb;
      t *= 1.0 - vals[e].a;
    }
  }
  outColor = vec4(clamp(c + t * uBackground, 0.0, 1.0), 1.0);
}`;

  // a quilt image's tile (refined and exact frames) or the whole quilt
  const BLIT_FS = `#version 300 es
precision highp float;
precision highp int;
uniform sampler2D uImage;
uniform ivec2 uSrc;     // the top-left texel of what is shown (the image's top row is texel row 0)
uniform ivec2 uSize;    // its size
uniform ivec2 uOrigin;
out vec4 outColor;
void main() {
  ivec2 f = ivec2(gl_FragCoord.xy) - uOrigin;
  outColor = vec4(texelFetch(uImage, uSrc + ivec2(f.x, uSize.y - 1 - f.y), 0).rgb, 1.0);
}`;

  // the preview: the held reference re-projected to a new pose by a backward search, one pass like a view's warp.
  // Each pixel of the new view looks for the surface point of the held reference that lands on it: guess a point,
  // follow the new view's ray to its depth, look where that lies in the held reference, read the depth there,
  // and repeat (the warp's fixed-point refinement, in 3-D). Where a turn uncovers what the reference never saw,
  // no surface agrees with the ray: the pixel shows the background colour (neutral), not a ghost of the nearest
  // surface, for the ~100 ms until the server's reference arrives.
  const PREVIEW_FS = `#version 300 es
precision highp float;
precision highp int;
precision highp sampler2DArray;
uniform sampler2D uDisp0;     // R16F disparity of the source reference (layer 0: the front)
uniform sampler2DArray uSrc;  // its colour as the warp shows it at its own place (layers composited)
uniform ivec2 uSize;
uniform ivec2 uOrigin;
uniform vec2 uSrcShift;       // the source reference's offset from the grid's reference (Δcol, Δrow)
uniform vec2 uDstShift;       // the target view's offset from the grid's reference
uniform vec3 uE0, uR0, uU0, uF0;
uniform vec2 uTan0;
uniform vec2 uDepth0;         // (alpha, beta): d = alpha / Z_e − beta, the held frame's
uniform vec3 uE1, uR1, uU1, uF1;
uniform vec2 uTan1;
uniform vec2 uDepth1;         // the new pose's
uniform int uIter;
uniform float uTolerance;     // relative depth mismatch beyond which a pixel is a hole
uniform vec3 uBackground;
out vec4 outColor;

float dispAt(vec2 s) {
  s = clamp(s, vec2(0.0), vec2(uSize - 1));
  ivec2 p0 = ivec2(s);
  vec2 f = s - vec2(p0);
  ivec2 p1 = min(p0 + 1, uSize - 1);
  float a = texelFetch(uDisp0, p0, 0).r, b = texelFetch(uDisp0, ivec2(p1.x, p0.y), 0).r;
  float c = texelFetch(uDisp0, ivec2(p0.x, p1.y), 0).r, d = texelFetch(uDisp0, p1, 0).r;
  float top = a + (b - a) * f.x, bot = c + (d - c) * f.x;
  return top + (bot - top) * f.y;
}
vec3 rayDir(vec2 pix, vec3 R, vec3 U, vec3 F, vec2 t) {  // forward component 1
  vec2 W = vec2(uSize);
  vec2 q = vec2(2.0 * (pix.x + 0.5) / W.x - 1.0, 1.0 - 2.0 * (pix.y + 0.5) / W.y) * t;
  return q.x * R + q.y * U + F;
}
vec2 project(vec3 P, vec3 E, vec3 R, vec3 U, vec3 F, vec2 t, out float z) {
  vec3 rel = P - E;
  z = max(dot(rel, F), 1e-4);
  vec2 q = vec2(dot(rel, R), dot(rel, U)) / (z * t);
  vec2 W = vec2(uSize);
  return vec2((q.x + 1.0) * 0.5 * W.x - 0.5, (1.0 - q.y) * 0.5 * W.y - 0.5);
}
void main() {
  ivec2 f = ivec2(gl_FragCoord.xy) - uOrigin;
  vec2 x = vec2(f.x, uSize.y - 1 - f.y);
  // the first guess: the held reference's surface behind the same pixel
  vec2 xs = clamp(x, vec2(0.0), vec2(uSize - 1));
  float zLast = -1.0;
  for (int i = 0; i < 16; i++) {
    if (i >= uIter) break;
    float d = dispAt(xs);
    float z0 = uDepth0.x / max(d + uDepth0.y, 1e-6);
    vec3 P = uE0 + z0 * rayDir(xs + d * uSrcShift, uR0, uU0, uF0, uTan0);   // that surface point, in 3-D
    float z1;
    project(P, uE1, uR1, uU1, uF1, uTan1, z1);
    float d1 = uDepth1.x / z1 - uDepth1.y;
    vec3 Q = uE1 + z1 * rayDir(x + d1 * uDstShift, uR1, uU1, uF1, uTan1);     // this pixel's ray at its depth
    float zq;
    vec2 c0 = project(Q, uE0, uR0, uU0, uF0, uTan0, zq);
    float dq = uDepth0.x / zq - uDepth0.y;
    xs = clamp(c0 - dq * uSrcShift, vec2(0.0), vec2(uSize - 1));          // where it lies in the reference
    zLast = zq;
  }
  // the search has settled on a surface only where this pixel's ray meets it: the point on the ray and the
  // reference's surface where that point lies agree in depth. Where they do not, the ray passes beside every
  // surface the reference saw (or the search alternated between two): a hole, shown in the background colour
  float zr = uDepth0.x / max(dispAt(xs) + uDepth0.y, 1e-6);
  if (abs(zLast - zr) > uTolerance * zr) { outColor = vec4(uBackground, 1.0); return; }
  outColor = vec4(texture(uSrc, vec3((xs + 0.5) / vec2(uSize), 0.0)).rgb, 1.0);
}`;

  // a splat paint may take this long (ms) before the page shows the backward method instead (the preview's target)
  const SPLAT_BUDGET_MS = 50;
  const SPLAT_RETRY_MS = 3000;
  const PROBE_PX = 48;  // the side of the probe's tile

  function compile(gl, vs, fs) {
    function shader(type, src) {
      const s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error("shader: " + gl.getShaderInfoLog(s));
      return s;
    }
    const p = gl.createProgram();
    gl.attachShader(p, shader(gl.VERTEX_SHADER, vs));
    gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error("program: " + gl.getProgramInfoLog(p));
    const n = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS), loc = {};
    for (let i = 0; i < n; i++) {
      const name = gl.getActiveUniform(p, i).name;
      loc[name] = gl.getUniformLocation(p, name);
    }
    return { program: p, loc: loc };
  }

  // ------------------------------------------------------------------ camera geometry (lfnet.serve.scene)
  function sub(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
  function add(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
  function scale(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
  function dot(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
  function cross(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
  function norm(a) { return scale(a, 1 / Math.hypot(a[0], a[1], a[2])); }
  // Rodrigues' rotation of v about the unit axis by deg degrees (right-handed)
  function rotate(v, axis, deg) {
    const a = deg * Math.PI / 180, c = Math.cos(a), s = Math.sin(a);
    return add(add(scale(v, c), scale(cross(axis, v), s)), scale(axis, dot(axis, v) * (1 - c)));
  }
  // lfnet.serve.scene.orbit_camera of the configured camera (cfg.camera, its pose (0, 0, |eye − target|)):
  // the camera of `pose` with its basis, field of view and depth model (d = alpha / Z_e − beta)
  // (focalPx: the focal length in pixels of the picture the depth model is for; default the configured view's)
  function orbitCamera(base, pose, keepCone, focalPx) {
    const target = base.target;
    let d0 = sub(base.eye, target);
    const dist0 = Math.hypot(d0[0], d0[1], d0[2]);
    d0 = scale(d0, 1 / dist0);
    let d = rotate(d0, base.right, -pose.elevation), up = rotate(base.up, base.right, -pose.elevation);
    d = rotate(d, base.up, pose.azimuth);
    up = rotate(up, base.up, pose.azimuth);
    const shift = pose.distance - dist0;
    const far = base.far + shift;
    let near = Math.max(base.near + shift, 1e-3);
    near = near < far ? near : 0.5 * far;
    const eye = add(target, scale(d, pose.distance));
    const fwd = norm(sub(target, eye));
    const right = norm(cross(fwd, up));
    const trueUp = cross(right, fwd);
    const baseline = keepCone ? base.baseline * pose.distance / dist0 : base.baseline;
    const conv = base.convergence === null ? null : Math.max(base.convergence + shift, 1e-3);
    const alpha = baseline * (focalPx || base.focal_px);
    return { eye: eye, target: target, right: right, up: trueUp, forward: fwd, near: near, far: far,
             tan_half_fov_x: base.tan_half_fov_x, tan_half_fov_y: base.tan_half_fov_y, baseline: baseline,
             convergence: conv, focal_px: base.focal_px, width: base.width, height: base.height,
             depth: { alpha: alpha, beta: conv === null ? 0 : alpha / conv } };
  }

  // ------------------------------------------------------------------ the warper
  function create(canvas, options) {
    const gl = canvas.getContext("webgl2", Object.assign({ antialias: false, depth: true, alpha: false,
                                                           preserveDrawingBuffer: true }, options || {}));
    if (!gl) return null;
    const warp = compile(gl, FULLSCREEN_VS, WARP_FS);
    const splats = {};  // K → the splat program for K layers, compiled at its first use
    function splatProgram(K) { return splats[K] || (splats[K] = compile(gl, FULLSCREEN_VS, SPLAT_FS(K))); }
    const blit = compile(gl, FULLSCREEN_VS, BLIT_FS);
    const preview = compile(gl, FULLSCREEN_VS, PREVIEW_FS);
    const vao = gl.createVertexArray();
    const one = new Uint8Array(4);
    const st = { ref: null, quiltTex: null, quiltSize: null, src: null, fbo: null, previewIter: 3, previewTolerance: 0.3,
                 splatRates: [], splatBudgetMs: SPLAT_BUDGET_MS, forceLayerWarp: null, lastMethod: null,
                 lastWork: 0, splatTimed: {}, splatTried: 0 };
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
    gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);
    gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);

    function texArray(internal, format, type, w, h, layers, filter) {
      const t = gl.createTexture();
      gl.bindTexture(gl.TEXTURE_2D_ARRAY, t);
      gl.texStorage3D(gl.TEXTURE_2D_ARRAY, 1, internal, w, h, layers);
      for (const p of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER]) gl.texParameteri(gl.TEXTURE_2D_ARRAY, p, filter);
      gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
      gl.texParameteri(gl.TEXTURE_2D_ARRAY, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
      return t;
    }
    function tex2d(internal, w, h, filter) {
      const t = gl.createTexture();
      gl.bindTexture(gl.TEXTURE_2D, t);
      gl.texStorage2D(gl.TEXTURE_2D, 1, internal, w, h);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, filter);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, filter);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
      return t;
    }
    function dropReference(ref) {
      if (!ref) return;
      ref.refs.forEach(function (r) {
        [r.color, r.disp, r.disp0, r.span, r.count].forEach(function (t) { if (t) gl.deleteTexture(t); });
      });
    }

    // ref: {width, height, grid: [rows, cols], refIndex: [r, c], layers, refineSteps, background, nearest,
    //       refs: [{pos: [row, col], colors: [ImageBitmap | ImageData, ...], disparities: [Uint16Array, ...]}],
    //       camera: the frame's reference camera with its depth model}
    function setReference(ref) {
      const W = ref.width, H = ref.height, K = ref.layers;
      const refs = ref.refs.map(function (r) {
        // LINEAR: the preview may sample it directly (the warp reads texelFetch, where the filter plays no part)
        const color = texArray(gl.RGBA8, gl.RGBA, gl.UNSIGNED_BYTE, W, H, K, gl.LINEAR);
        for (let k = 0; k < K; k++) {
          gl.texSubImage3D(gl.TEXTURE_2D_ARRAY, 0, 0, 0, k, W, H, 1, gl.RGBA, gl.UNSIGNED_BYTE, r.colors[k]);
        }
        const disp = texArray(gl.R16F, gl.RED, gl.HALF_FLOAT, W, H, K, gl.NEAREST);
        for (let k = 0; k < K; k++) {
          gl.texSubImage3D(gl.TEXTURE_2D_ARRAY, 0, 0, 0, k, W, H, 1, gl.RED, gl.HALF_FLOAT, r.disparities[k]);
        }
        const disp0 = tex2d(gl.R16F, W, H, gl.NEAREST);
        gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, W, H, gl.RED, gl.HALF_FLOAT, r.disparities[0]);
        let span = null, count = null;
        if (r.spans && r.count) {  // the splat's inputs (layers): each layer's far and near disparity, the counts
          span = texArray(gl.R16F, gl.RED, gl.HALF_FLOAT, W, H, 2 * K, gl.NEAREST);
          for (let k = 0; k < K; k++) {
            for (let e = 0; e < 2; e++) {
              gl.texSubImage3D(gl.TEXTURE_2D_ARRAY, 0, 0, 0, 2 * k + e, W, H, 1, gl.RED, gl.HALF_FLOAT,
                               r.spans[k].subarray(e * W * H, (e + 1) * W * H));
            }
          }
          count = gl.createTexture();
          gl.bindTexture(gl.TEXTURE_2D, count);
          gl.texStorage2D(gl.TEXTURE_2D, 1, gl.R8UI, W, H);
          gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
          gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
          gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, W, H, gl.RED_INTEGER, gl.UNSIGNED_BYTE, r.count);
        }
        return { pos: r.pos, color: color, disp: disp, disp0: disp0, halves: r.disparities, span: span, count: count,
                 range: r.range, spans: r.spans, counts: r.count };
      });
      dropReference(st.ref);
      st.ref = Object.assign({}, ref, { refs: refs });
      if (splatPossible()) splatProgram(K);  // compiled (linked) now, not in the first paint
      makePreviewSource();
    }

    function viewOffset(v, pos) {
      const cols = st.ref.grid[1];
      return [(v % cols) - pos[1], Math.floor(v / cols) - pos[0]];
    }
    // the layered warp the page can show: the server's splat when it sent the splat's inputs
    function splatPossible() {
      const ref = st.ref;
      return !!(ref && ref.layers > 1 && ref.layerWarp === "splat" && ref.refs.every(function (r) { return r.count; }));
    }
    // the splat's work for views `views` of the held reference: per view, its pixels × layers × the sources each
    // pixel visits (as the shader searches: the rows the reference's disparity range times the row shift spans,
    // and per row the columns the disparities landing on that row allow). The reference view (no shift) reads
    // only its own layers: no work.
    function splatWork(views) {
      const ref = st.ref;
      let work = 0;
      views.forEach(function (v) {
        const r = ref.refs[ref.nearest[v]], off = viewOffset(v, r.pos), span = r.range ? r.range[1] - r.range[0] : 0;
        const dc = Math.abs(off[0]), dr = Math.abs(off[1]);
        if (dc === 0 && dr === 0) return;
        const cols = (dr === 0 ? dc * span : Math.min(dc * span, 2 * dc / dr)) + 3;
        work += ref.width * ref.height * ref.layers * (dr * span + 3) * cols;
      });
      return work;
    }
    // the splat's expected time (ms) for `views`: its work at the median rate of its last paints (null: unknown)
    function splatEstimate(views) {
      if (!st.splatRates.length || !st.ref) return null;
      const sorted = st.splatRates.slice().sort(function (a, b) { return a - b; });
      return sorted[Math.floor(sorted.length / 2)] * splatWork(views);
    }
    // the first rate: the splat of view v timed on a small tile at the image's centre (scissored; drawn twice, the
    // first draw compiles the shader), its work scaled to the tile. A whole first paint could take seconds.
    function probeRate(v) {
      const ref = st.ref, W = ref.width, H = ref.height, n = Math.min(PROBE_PX, W, H);
      const x0 = Math.floor((W - n) / 2), y0 = Math.floor((H - n) / 2), px = new Uint8Array(4);
      gl.bindFramebuffer(gl.FRAMEBUFFER, target(W, H).fb);
      gl.enable(gl.SCISSOR_TEST);
      gl.scissor(x0, y0, n, n);
      let ms = 0;
      for (let i = 0; i < 2; i++) {
        const t0 = performance.now();
        drawWarp(v, 0, 0, "splat");
        gl.readPixels(x0, y0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
        ms = performance.now() - t0;
      }
      gl.disable(gl.SCISSOR_TEST);
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      st.splatTimed[ref.layers] = true;
      const work = splatWork([v]) * n * n / (W * H);
      if (work > 0) st.splatRates.push(ms / work);
    }
    // the layered warp for a paint of `views`: the splat, unless its expected time says it would not fit the frame
    // budget; then the backward method (the page says which it shows). The first rate comes from a probe
    // (probeRate). A near miss is tried again every few seconds (the load may have passed), a far one (≤ 10× the
    // budget) every half minute, anything slower not at all (a paint of seconds would stall the page).
    function layerMethod(views) {
      if (!st.ref || st.ref.layers === 1) return null;
      if (st.forceLayerWarp) return st.forceLayerWarp === "splat" && !splatPossible() ? "backward" : st.forceLayerWarp;
      if (!splatPossible()) return "backward";
      if (splatWork(views) === 0) return "splat";  // the reference view: its own layers
      if (!st.splatRates.length) probeRate(views.find(function (v) { return splatWork([v]) > 0; }));
      const ms = splatEstimate(views);
      if (ms === null) return "backward";
      if (ms > st.splatBudgetMs) {
        const wait = ms <= 2 * st.splatBudgetMs ? SPLAT_RETRY_MS : ms <= 10 * st.splatBudgetMs ? 10 * SPLAT_RETRY_MS : null;
        if (wait === null || performance.now() - st.splatTried < wait) return "backward";
        st.splatTried = performance.now();
      }
      return "splat";
    }
    function drawWarp(v, x0, y0, method) {
      const ref = st.ref, r = ref.refs[ref.nearest[v]];
      const useSplat = method === "splat";
      const prog = useSplat ? splatProgram(ref.layers) : warp, L = prog.loc;
      gl.useProgram(prog.program);
      gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D_ARRAY, r.color);
      gl.activeTexture(gl.TEXTURE1); gl.bindTexture(gl.TEXTURE_2D_ARRAY, r.disp);
      gl.uniform1i(L.uColor, 0); gl.uniform1i(L.uDisp, 1);
      if (useSplat) {
        gl.activeTexture(gl.TEXTURE2); gl.bindTexture(gl.TEXTURE_2D_ARRAY, r.span);
        gl.activeTexture(gl.TEXTURE3); gl.bindTexture(gl.TEXTURE_2D, r.count);
        gl.uniform1i(L.uSpan, 2); gl.uniform1i(L.uCount, 3);
        gl.uniform2fv(L.uRange, r.range);
        gl.uniform1f(L.uMerge, ref.merge);
      } else {
        gl.uniform1i(L.uLayered, ref.layers > 1 ? 1 : 0);
      }
      gl.uniform2fv(L.uShift, viewOffset(v, r.pos));
      gl.uniform2i(L.uSize, ref.width, ref.height);
      gl.uniform2i(L.uOrigin, x0, y0);
      gl.uniform1i(L.uLayers, ref.layers);
      gl.uniform1i(L.uSteps, ref.refineSteps);
      gl.uniform3fv(L.uBackground, ref.background);
      gl.viewport(x0, y0, ref.width, ref.height);
      gl.disable(gl.DEPTH_TEST);
      gl.bindVertexArray(vao);
      gl.drawArrays(gl.TRIANGLES, 0, 3);
    }
    function size(w, h) { if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; } }

    // the view v of the held reference into the whole canvas; returns the layered warp used (null: one layer)
    function drawView(v) {
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      size(st.ref.width, st.ref.height);
      const method = layerMethod([v]);
      drawWarp(v, 0, 0, method);
      st.lastWork = method === "splat" ? splatWork([v]) : 0;
      return (st.lastMethod = method);
    }
    // every view into its quilt tile (view 0 bottom-left, to the right, then upwards)
    function drawQuilt(qcols, qrows) {
      const W = st.ref.width, H = st.ref.height;
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      size(qcols * W, qrows * H);
      const n = st.ref.grid[0] * st.ref.grid[1];
      const all = Array.from({ length: n }, function (_, v) { return v; });
      const method = layerMethod(all);
      for (let v = 0; v < n; v++) drawWarp(v, (v % qcols) * W, Math.floor(v / qcols) * H, method);
      st.lastWork = method === "splat" ? splatWork(all) : 0;
      return (st.lastMethod = method);
    }
    // the page's paint reports the time of its last splat paint (its pixels done): the running time per unit of
    // work that decides whether the next paint can splat
    function noteSplatTime(ms) {
      const K = st.ref ? st.ref.layers : 0;
      if (!st.lastWork) return;  // the reference view: its own layers, nothing searched
      if (!st.splatTimed[K]) { st.splatTimed[K] = true; return; }  // the first with K includes compiling its shader
      st.splatRates.push(ms / st.lastWork);  // the last few: their median is what one slow paint cannot move
      if (st.splatRates.length > 7) st.splatRates.shift();
    }
    // the view v's pixels as RGBA, top row first (readPixels of an offscreen target); with cam, its preview
    function readView(v, cam, method) {
      const W = st.ref.width, H = st.ref.height;
      const fbo = target(W, H);
      gl.bindFramebuffer(gl.FRAMEBUFFER, fbo.fb);
      if (cam) drawPreviewView(cam, v, 0, 0); else drawWarp(v, 0, 0, method === undefined ? layerMethod([v]) : method);
      const px = new Uint8Array(W * H * 4);
      gl.readPixels(0, 0, W, H, gl.RGBA, gl.UNSIGNED_BYTE, px);
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      const out = new Uint8Array(W * H * 4);
      for (let y = 0; y < H; y++) out.set(px.subarray((H - 1 - y) * W * 4, (H - y) * W * 4), y * W * 4);
      return out;
    }
    // what the shader reads, for tests: per reference its grid position, each layer's RGBA texels as uploaded
    // (read back from the texture, top row first) and its half-float disparity as received
    function readInputs() {
      const ref = st.ref, W = ref.width, H = ref.height, fb = gl.createFramebuffer();
      gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
      const out = ref.refs.map(function (r) {
        const colors = [];
        for (let k = 0; k < ref.layers; k++) {
          gl.framebufferTextureLayer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, r.color, 0, k);
          const px = new Uint8Array(W * H * 4);
          gl.readPixels(0, 0, W, H, gl.RGBA, gl.UNSIGNED_BYTE, px);  // texel row 0 is the image's top row
          colors.push(px);
        }
        return { pos: r.pos, colors: colors, disparities: r.halves, spans: r.spans, count: r.counts, range: r.range };
      });
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      gl.deleteFramebuffer(fb);
      return out;
    }
    function target(W, H) {
      if (st.fbo && st.fbo.w === W && st.fbo.h === H) return st.fbo;
      if (st.fbo) { gl.deleteFramebuffer(st.fbo.fb); gl.deleteTexture(st.fbo.tex); }
      const tex = tex2d(gl.RGBA8, W, H, gl.NEAREST);
      const fb = gl.createFramebuffer();
      gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
      gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, tex, 0);
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      st.fbo = { fb: fb, tex: tex, w: W, h: H };
      return st.fbo;
    }

    // the preview's source: the reference nearest the grid's reference, as the warp shows it at its own place
    // (its layers composited), in a texture of its own
    function makePreviewSource() {
      const ref = st.ref, W = ref.width, H = ref.height;
      let best = 0, bestD = Infinity;
      ref.refs.forEach(function (r, i) {
        const d = Math.hypot(r.pos[0] - ref.refIndex[0], r.pos[1] - ref.refIndex[1]);
        if (d < bestD) { best = i; bestD = d; }
      });
      const r = ref.refs[best];
      if (ref.layers === 1) {  // its own colour, as received: no pass needed
        st.src = Object.assign(st.src || {}, { view: r.color, ref: best });
        return;
      }
      if (st.src && !st.src.fb) st.src = null;
      if (st.src && (st.src.w !== W || st.src.h !== H)) { gl.deleteFramebuffer(st.src.fb); gl.deleteTexture(st.src.tex); st.src = null; }
      if (!st.src) {
        const tex = texArray(gl.RGBA8, gl.RGBA, gl.UNSIGNED_BYTE, W, H, 1, gl.LINEAR);
        const fb = gl.createFramebuffer();
        gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
        gl.framebufferTextureLayer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, tex, 0, 0);
        st.src = { fb: fb, tex: tex, w: W, h: H };
      }
      gl.bindFramebuffer(gl.FRAMEBUFFER, st.src.fb);
      const view = r.pos[0] * ref.grid[1] + r.pos[1];
      const saved = ref.nearest;
      ref.nearest = saved.slice(); ref.nearest[view] = best;
      drawWarp(view, 0, 0, "backward");  // a zero shift: its own pixels (layers composited over the background)
      ref.nearest = saved;
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      st.src.ref = best;
      st.src.view = st.src.tex;
    }
    function drawPreviewView(cam, v, x0, y0) {
      const ref = st.ref, W = ref.width, H = ref.height, r = ref.refs[st.src.ref];
      const c0 = ref.camera, L = preview.loc;
      gl.useProgram(preview.program);
      gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D, r.disp0);
      gl.activeTexture(gl.TEXTURE1); gl.bindTexture(gl.TEXTURE_2D_ARRAY, st.src.view);
      gl.uniform1i(L.uDisp0, 0); gl.uniform1i(L.uSrc, 1);
      gl.uniform2i(L.uSize, W, H);
      gl.uniform2i(L.uOrigin, x0, y0);
      gl.uniform2fv(L.uSrcShift, [r.pos[1] - ref.refIndex[1], r.pos[0] - ref.refIndex[0]]);
      const cols = ref.grid[1];
      gl.uniform2fv(L.uDstShift, [(v % cols) - ref.refIndex[1], Math.floor(v / cols) - ref.refIndex[0]]);
      gl.uniform3fv(L.uE0, c0.eye); gl.uniform3fv(L.uR0, c0.right); gl.uniform3fv(L.uU0, c0.up);
      gl.uniform3fv(L.uF0, c0.forward);
      gl.uniform2fv(L.uTan0, [c0.tan_half_fov_x, c0.tan_half_fov_y]);
      gl.uniform2fv(L.uDepth0, [c0.depth.alpha, c0.depth.beta]);
      gl.uniform3fv(L.uE1, cam.eye); gl.uniform3fv(L.uR1, cam.right); gl.uniform3fv(L.uU1, cam.up);
      gl.uniform3fv(L.uF1, cam.forward);
      gl.uniform2fv(L.uTan1, [cam.tan_half_fov_x, cam.tan_half_fov_y]);
      gl.uniform2fv(L.uDepth1, [cam.depth.alpha, cam.depth.beta]);
      gl.uniform1i(L.uIter, st.previewIter);
      gl.uniform1f(L.uTolerance, st.previewTolerance);
      gl.uniform3fv(L.uBackground, ref.background);
      gl.viewport(x0, y0, W, H);
      gl.disable(gl.DEPTH_TEST);
      gl.bindVertexArray(vao);
      gl.drawArrays(gl.TRIANGLES, 0, 3);
    }
    // the held reference re-projected to camera `cam` (orbitCamera), view v (or every view into the quilt)
    function drawPreview(cam, v, quilt) {
      const W = st.ref.width, H = st.ref.height;
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      if (!quilt) { size(W, H); drawPreviewView(cam, v, 0, 0); return; }
      size(quilt[0] * W, quilt[1] * H);
      const n = st.ref.grid[0] * st.ref.grid[1];
      for (let k = 0; k < n; k++) drawPreviewView(cam, k, (k % quilt[0]) * W, Math.floor(k / quilt[0]) * H);
    }

    // a quilt image (refined and exact frames): view v's tile, or the whole quilt
    function setQuiltImage(img) {
      if (st.quiltTex && (st.quiltSize[0] !== img.width || st.quiltSize[1] !== img.height)) {
        gl.deleteTexture(st.quiltTex); st.quiltTex = null;
      }
      if (!st.quiltTex) { st.quiltTex = tex2d(gl.RGBA8, img.width, img.height, gl.NEAREST); st.quiltSize = [img.width, img.height]; }
      gl.bindTexture(gl.TEXTURE_2D, st.quiltTex);
      gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, gl.RGBA, gl.UNSIGNED_BYTE, img);
    }
    function drawQuiltImage(tile) {  // tile: {x, y, w, h} in image pixels (top-left origin); null: all of it
      const t = tile || { x: 0, y: 0, w: st.quiltSize[0], h: st.quiltSize[1] };
      gl.bindFramebuffer(gl.FRAMEBUFFER, null);
      size(t.w, t.h);
      gl.useProgram(blit.program);
      gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D, st.quiltTex);
      gl.uniform1i(blit.loc.uImage, 0);
      gl.uniform2i(blit.loc.uSrc, t.x, t.y);
      gl.uniform2i(blit.loc.uSize, t.w, t.h);
      gl.uniform2i(blit.loc.uOrigin, 0, 0);
      gl.viewport(0, 0, t.w, t.h);
      gl.disable(gl.DEPTH_TEST);
      gl.bindVertexArray(vao);
      gl.drawArrays(gl.TRIANGLES, 0, 3);
    }

    return {
      gl: gl,
      renderer: (function () {
        const ext = gl.getExtension("WEBGL_debug_renderer_info");
        return ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER);
      })(),
      get reference() { return st.ref; },
      setReference: setReference, drawView: drawView, drawQuilt: drawQuilt, readView: readView, readInputs: readInputs,
      layerMethod: layerMethod, noteSplatTime: noteSplatTime, splatEstimate: splatEstimate,
      set layerWarp(m) { st.forceLayerWarp = m; },  // "splat" | "backward" | null (automatic): for tests, benchmarks
      set splatBudgetMs(ms) { st.splatBudgetMs = ms; }, get lastMethod() { return st.lastMethod; },
      drawPreview: drawPreview, setQuiltImage: setQuiltImage, drawQuiltImage: drawQuiltImage,
      sync: function () { gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, one); },
      set previewIterations(n) { st.previewIter = n; },
      set previewTolerance(t) { st.previewTolerance = t; },
    };
  }

  // the payloads of a reference frame (its header and binary messages as Blobs) → what setReference takes
  async function decodeReference(header, blobs) {
    const K = header.layers, n = header.reference_views.length, W = header.width, H = header.height;
    const refs = [];
    for (let i = 0; i < n; i++) {
      refs.push({ pos: header.warp.positions[i], colors: new Array(K), disparities: new Array(K),
                  spans: K > 1 ? new Array(K) : null, count: null,
                  range: header.warp.ranges ? header.warp.ranges[i] : null });
    }
    async function inflate(blob, encoding) {
      let stream = blob.stream();
      if (encoding === "deflate") stream = stream.pipeThrough(new DecompressionStream("deflate"));
      return new Response(stream).arrayBuffer();
    }
    await Promise.all(header.payloads.map(async function (p, j) {
      const r = refs[p.reference];
      if (p.kind === "color") {
        r.colors[p.layer] = await createImageBitmap(blobs[j], { premultiplyAlpha: "none", colorSpaceConversion: "none" });
      } else if (p.kind === "disparity" || p.kind === "span") {
        const buf = await inflate(blobs[j], p.encoding);
        const want = (p.kind === "span" ? 4 : 2) * W * H;
        if (buf.byteLength !== want) throw new Error(p.kind + " payload of " + buf.byteLength + " bytes, not " + want);
        if (p.kind === "span") r.spans[p.layer] = new Uint16Array(buf); else r.disparities[p.layer] = new Uint16Array(buf);
      } else if (p.kind === "count") {
        const buf = await inflate(blobs[j], p.encoding);
        if (buf.byteLength !== W * H) throw new Error("count payload of " + buf.byteLength + " bytes");
        r.count = new Uint8Array(buf);
      }
    }));
    const w = header.warp;
    return { width: W, height: H, grid: w.grid, refIndex: w.ref_index, layers: K, refineSteps: w.refine_steps,
             background: w.background, nearest: w.nearest, refs: refs, layerWarp: w.layer_warp || null,
             merge: w.merge || 0,
             camera: Object.assign({}, w.view, { depth: w.depth }) };
  }

  root.LFWarp = { create: create, decodeReference: decodeReference, orbitCamera: orbitCamera };
})(typeof window !== "undefined" ? window : this);
