// hemicam's live viewer: a hand-written WebGL2 renderer of the streamed equirectangular
// panorama. Rig frame: +Z the prism axis (up); the panorama's column u shows azimuth
// 180° − 360°·u, row 0 the zenith, its last row the rig's lowest elevation.
"use strict";

const canvas = document.getElementById("view");
const info = document.getElementById("info");
const gl = canvas.getContext("webgl2", { preserveDrawingBuffer: true, antialias: true });

// State, also read by the end-to-end browser test.
const state = {
  mode: "perspective",
  yaw: 0, pitch: 50, fov: 90,          // perspective (degrees)
  fishYaw: 0, fishPitch: 90, fishFov: 140,
  panYaw: 0, panZoom: 1,               // equirect
  orbitYaw: 30, orbitPitch: -30, orbitDist: 2.6, // pyramid
  cells: false,
  seq: 0, framesReceived: 0, framesDrawn: 0, rig: null, error: null,
  transport: "connecting", // "h264" (Media Source Extensions) or "jpeg"
  videoBytes: 0,
};
window.hemicam = state;

function fail(msg) {
  state.error = msg;
  document.getElementById("error").textContent = msg;
}
if (!gl) fail("This browser has no WebGL2.");

const VERT_FULL = `#version 300 es
in vec2 pos; out vec2 ndc;
void main() { ndc = pos; gl_Position = vec4(pos, 0.0, 1.0); }`;

const VERT_MESH = `#version 300 es
in vec3 pos; uniform mat4 mvp; out vec3 world;
void main() { world = pos; gl_Position = mvp * vec4(pos, 1.0); }`;

// Shared sampling and cell overlay.
const COMMON = `
precision highp float;
uniform sampler2D pano; uniform float minEl; uniform bool haveFrame;
uniform bool showCells; uniform vec3 edges[48]; uniform int edgeStart[8]; uniform int cellCount;
const float PI = 3.141592653589793;
vec3 palette(int k) {
  vec3 p[7] = vec3[7](vec3(1,.85,.2), vec3(.9,.3,.3), vec3(.3,.8,.3), vec3(.3,.5,1), vec3(.9,.5,.1), vec3(.7,.3,.9), vec3(.2,.8,.8));
  return p[k % 7];
}
vec3 shade(vec3 d) {
  d = normalize(d);
  float el = asin(clamp(d.z, -1.0, 1.0));
  float az = atan(d.y, d.x);
  float u = fract((PI - az) / (2.0 * PI));
  float v = (PI / 2.0 - el) / (PI / 2.0 - minEl);
  vec3 c;
  if (v > 1.0) c = vec3(0.12) + 0.04 * step(0.5, fract(el * 12.0));   // not seen by HEM
  else if (!haveFrame) c = vec3(0.2);
  else c = texture(pano, vec2(u, v)).rgb;
  if (showCells) {
    float px = max(length(fwidth(d)), 1e-5);
    for (int k = 0; k < 7; k++) {
      if (k >= cellCount) break;
      float m = 10.0;
      for (int j = edgeStart[k]; j < edgeStart[k + 1]; j++) m = min(m, dot(edges[j], d));
      if (m >= 0.0) {
        c = mix(c, palette(k), 0.22);
        if (m < 1.5 * px) c = mix(c, vec3(1.0, 0.1, 0.6), 0.9);
      }
    }
  }
  return c;
}`;

const FRAG_VIEW = `#version 300 es
${COMMON}
in vec2 ndc; out vec4 color;
uniform int mode; uniform vec3 fwd; uniform vec3 right; uniform vec3 up;
uniform float tanHalf; uniform float aspect; uniform float fishHalf;
uniform float panYaw; uniform float panZoom;
void main() {
  vec3 d;
  if (mode == 0) {
    d = fwd + ndc.x * tanHalf * aspect * right + ndc.y * tanHalf * up;
  } else if (mode == 1) {
    vec2 p = vec2(ndc.x * aspect, ndc.y);           // height spans ±1
    float r = length(p);
    float th = r * fishHalf;
    if (th > PI) { color = vec4(0.0, 0.0, 0.0, 1.0); return; }
    vec2 q = r > 0.0 ? p / r : vec2(0.0);
    d = cos(th) * fwd + sin(th) * (q.x * right + q.y * up);
  } else {
    // Flat equirectangular: the whole panorama fits the width at zoom 1.
    float u = 0.5 + ndc.x * 0.5 / panZoom;
    float vspan = (PI / 2.0 - minEl) / (2.0 * PI) * 2.0;  // panorama height / width
    float y = ndc.y * 0.5 / panZoom / aspect / vspan;     // ±0.5 over the panorama's height at zoom 1
    float v = 0.5 - y;
    if (v < 0.0 || v > 1.0) { color = vec4(0.07, 0.07, 0.07, 1.0); return; }
    float az = PI - 2.0 * PI * u + panYaw;
    float el = PI / 2.0 - v * (PI / 2.0 - minEl);
    d = vec3(cos(el) * cos(az), cos(el) * sin(az), sin(el));
  }
  color = vec4(shade(d), 1.0);
}`;

const FRAG_MESH = `#version 300 es
${COMMON}
in vec3 world; out vec4 color;
void main() { color = vec4(shade(world), 1.0); }`;

function compile(vs, fs) {
  const prog = gl.createProgram();
  for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
    const s = gl.createShader(type);
    gl.shaderSource(s, src);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
    gl.attachShader(prog, s);
  }
  gl.linkProgram(prog);
  if (!gl.getProgramParameter(prog, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(prog));
  return prog;
}

let viewProg, meshProg, quad, mesh = null, tex;
const R = Math.PI / 180;
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]); return a.map((x) => x / l); };

function setup() {
  viewProg = compile(VERT_FULL, FRAG_VIEW);
  meshProg = compile(VERT_MESH, FRAG_MESH);
  quad = gl.createBuffer();
  gl.bindBuffer(gl.ARRAY_BUFFER, quad);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 3, -1, -1, 3]), gl.STATIC_DRAW);
  tex = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_2D, tex);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.REPEAT);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
}

// The cells as cones from O: inward normals of their edge planes; and the virtual
// pyramid as a mesh, each cell's polygon on its virtual camera's image plane.
let edgeData = new Float32Array(48 * 3), edgeStart = new Int32Array(8), cellCount = 0;
function buildRig(rig) {
  let n = 0;
  const positions = [];
  const fSide = rig.cells.length > 1 ? rig.cells[1].focal_px : rig.cells[0].focal_px;
  rig.cells.slice(0, 7).forEach((cell, k) => {
    edgeStart[k] = n;
    const c = cell.corners;
    const centroid = norm(c.reduce((s, p) => [s[0] + p[0], s[1] + p[1], s[2] + p[2]], [0, 0, 0]));
    for (let j = 0; j < c.length && n < 48; j++) {
      let e = norm(cross(c[j], c[(j + 1) % c.length]));
      if (dot(e, centroid) < 0) e = e.map((x) => -x);
      edgeData.set(e, 3 * n++);
    }
    const onPlane = c.map((p) => { const s = cell.focal_px / dot(p, cell.axis) / fSide; return p.map((x) => x * s); });
    for (let j = 1; j + 1 < onPlane.length; j++) positions.push(...onPlane[0], ...onPlane[j], ...onPlane[j + 1]);
  });
  cellCount = Math.min(rig.cells.length, 7);
  edgeStart[cellCount] = n;
  for (let k = cellCount + 1; k < 8; k++) edgeStart[k] = n;
  mesh = { buffer: gl.createBuffer(), count: positions.length / 3 };
  gl.bindBuffer(gl.ARRAY_BUFFER, mesh.buffer);
  gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(positions), gl.STATIC_DRAW);
}

function commonUniforms(prog) {
  const u = (name) => gl.getUniformLocation(prog, name);
  gl.uniform1i(u("pano"), 0);
  gl.uniform1f(u("minEl"), state.rig.panorama.min_elevation_deg * R);
  gl.uniform1i(u("haveFrame"), state.framesReceived > 0 ? 1 : 0);
  gl.uniform1i(u("showCells"), state.cells ? 1 : 0);
  gl.uniform3fv(u("edges"), edgeData);
  gl.uniform1iv(u("edgeStart"), edgeStart);
  gl.uniform1i(u("cellCount"), cellCount);
}

function basis(yawDeg, pitchDeg) {
  const y = yawDeg * R, p = pitchDeg * R;
  const fwd = [Math.cos(p) * Math.cos(y), Math.cos(p) * Math.sin(y), Math.sin(p)];
  const right = [Math.sin(y), -Math.cos(y), 0];
  return { fwd, right, up: cross(right, fwd) };
}

// Column-major 4 × 4 helpers for the pyramid's orbit camera.
function perspective(fovy, aspect, near, far) {
  const f = 1 / Math.tan(fovy / 2);
  return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) / (near - far), -1, 0, 0, (2 * far * near) / (near - far), 0];
}
function lookAt(eye, target, upv) {
  const z = norm([eye[0] - target[0], eye[1] - target[1], eye[2] - target[2]]);
  const x = norm(cross(upv, z)), y = cross(z, x);
  return [x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0, -dot(x, eye), -dot(y, eye), -dot(z, eye), 1];
}
function mul(a, b) {
  const o = new Array(16).fill(0);
  for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) for (let k = 0; k < 4; k++) o[c * 4 + r] += a[k * 4 + r] * b[c * 4 + k];
  return o;
}

function resize() {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.round(canvas.clientWidth * dpr), h = Math.round(canvas.clientHeight * dpr);
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
}

let lastDraw = performance.now(), drawFps = 0;
function draw() {
  requestAnimationFrame(draw);
  if (!state.rig) return;
  resize();
  gl.viewport(0, 0, canvas.width, canvas.height);
  gl.clearColor(0.07, 0.07, 0.07, 1);
  gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  gl.activeTexture(gl.TEXTURE0);
  gl.bindTexture(gl.TEXTURE_2D, tex);
  const aspect = canvas.width / canvas.height;
  if (state.mode === "pyramid") {
    gl.useProgram(meshProg);
    commonUniforms(meshProg);
    const y = state.orbitYaw * R, p = state.orbitPitch * R, d = state.orbitDist;
    const eye = [d * Math.cos(p) * Math.cos(y), d * Math.cos(p) * Math.sin(y), d * Math.sin(p)];
    const mvp = mul(perspective(50 * R, aspect, 0.01, 100), lookAt(eye, [0, 0, 0.3], [0, 0, 1]));
    gl.uniformMatrix4fv(gl.getUniformLocation(meshProg, "mvp"), false, new Float32Array(mvp));
    gl.enable(gl.DEPTH_TEST);
    gl.bindBuffer(gl.ARRAY_BUFFER, mesh.buffer);
    const loc = gl.getAttribLocation(meshProg, "pos");
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 3, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.TRIANGLES, 0, mesh.count);
    gl.disable(gl.DEPTH_TEST);
  } else {
    gl.useProgram(viewProg);
    commonUniforms(viewProg);
    const u = (name) => gl.getUniformLocation(viewProg, name);
    const fish = state.mode === "fisheye";
    const b = fish ? basis(state.fishYaw, state.fishPitch) : basis(state.yaw, state.pitch);
    gl.uniform1i(u("mode"), { perspective: 0, fisheye: 1, equirect: 2 }[state.mode]);
    gl.uniform3fv(u("fwd"), b.fwd);
    gl.uniform3fv(u("right"), b.right);
    gl.uniform3fv(u("up"), b.up);
    gl.uniform1f(u("tanHalf"), Math.tan((state.fov * R) / 2));
    gl.uniform1f(u("aspect"), aspect);
    gl.uniform1f(u("fishHalf"), (state.fishFov * R) / 2);
    gl.uniform1f(u("panYaw"), state.panYaw * R);
    gl.uniform1f(u("panZoom"), state.panZoom);
    gl.bindBuffer(gl.ARRAY_BUFFER, quad);
    const loc = gl.getAttribLocation(viewProg, "pos");
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 2, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }
  // Draws that showed a panorama (none is drawn before the first frame's texture).
  if (state.framesReceived > 0) state.framesDrawn++;
  const now = performance.now();
  drawFps = 0.9 * drawFps + 0.1 * (1000 / Math.max(1, now - lastDraw));
  lastDraw = now;
}

// Frames received in the last two seconds, for the stream's rate.
let streamTimes = [];
function received(seq) {
  state.seq = seq;
  state.framesReceived++;
  const now = performance.now();
  streamTimes.push(now);
  while (streamTimes.length > 1 && now - streamTimes[0] > 2000) streamTimes.shift();
}

// The compressed stream: H.264 fragments from api/stream.mp4 appended through Media
// Source Extensions to a <video> whose frames become the texture, kept at the live
// edge. False where the browser or the server cannot (no MediaSource, the type not
// playable, the stream off: 404, or ?jpeg in the address), and the JPEGs take over.
async function playVideo() {
  if (!window.MediaSource || new URLSearchParams(location.search).has("jpeg")) return false;
  let r;
  try { r = await fetch("api/stream.mp4", { cache: "no-store" }); } catch (e) { return false; }
  const mime = r.ok && r.headers.get("X-Mime");
  if (!mime || !MediaSource.isTypeSupported(mime)) {
    if (r.body) r.body.cancel();
    return false;
  }
  const video = document.createElement("video");
  video.muted = true; video.playsInline = true; video.autoplay = true;
  video.style.cssText = "position:fixed;left:0;bottom:0;width:4px;height:4px;opacity:0;pointer-events:none";
  document.body.appendChild(video);
  const ms = new MediaSource();
  video.src = URL.createObjectURL(ms);
  await new Promise((ok) => ms.addEventListener("sourceopen", ok, { once: true }));
  const sb = ms.addSourceBuffer(mime);
  // Fragments at their own times (the encoder stamps each frame when it arrives), so
  // playback keeps the stitcher's real pace.
  sb.mode = "segments";
  const queue = [];
  const append = () => {
    if (sb.updating || !queue.length) return;
    const b = video.buffered;
    if (b.length && video.currentTime - b.start(0) > 10) { sb.remove(0, video.currentTime - 5); return; }
    sb.appendBuffer(queue.shift());
  };
  sb.addEventListener("updateend", append);
  // Stay near the live edge: play a little faster while behind (a seek restarts the
  // decoder at a key frame, so jump only when far behind).
  setInterval(() => {
    const b = video.buffered;
    if (!b.length) return;
    const end = b.end(b.length - 1), lag = end - video.currentTime;
    if (lag > 2 || video.currentTime < b.start(0)) video.currentTime = Math.max(b.start(0), end - 0.1);
    else video.playbackRate = lag > 0.3 ? 1.25 : 1;
    if (video.paused) video.play().catch(() => {});
  }, 250);
  let frames = 0;
  const upload = () => {
    gl.bindTexture(gl.TEXTURE_2D, tex);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGB, gl.RGB, gl.UNSIGNED_BYTE, video);
    received(++frames);
  };
  // Each animation frame takes the video's current frame when it moved on (a callback
  // per video frame, requestVideoFrameCallback, is throttled for a video not shown).
  let last = -1;
  const poll = () => {
    if (video.readyState >= 2 && video.currentTime !== last) { last = video.currentTime; upload(); }
    requestAnimationFrame(poll);
  };
  requestAnimationFrame(poll);
  state.videoQuality = () => video.getVideoPlaybackQuality();
  state.transport = "h264";
  const reader = r.body.getReader();
  (async () => {
    try {
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        state.videoBytes += value.length;
        queue.push(value);
        append();
      }
    } catch (e) { /* the connection ended */ }
    info.textContent = "stream ended (reload to reconnect)";
  })();
  return true;
}

// The JPEG stream: long-polls /api/frame.jpg for a frame newer than the last one shown.
async function pump() {
  state.transport = "jpeg";
  for (;;) {
    try {
      const r = await fetch(`api/frame.jpg?after=${state.seq}`, { cache: "no-store" });
      if (r.status === 503) continue;
      if (!r.ok) throw new Error(`frame: HTTP ${r.status}`);
      const seq = Number(r.headers.get("X-Frame-Seq"));
      const bmp = await createImageBitmap(await r.blob());
      gl.bindTexture(gl.TEXTURE_2D, tex);
      gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGB, gl.RGB, gl.UNSIGNED_BYTE, bmp);
      bmp.close();
      received(seq);
    } catch (e) {
      info.textContent = `stream: ${e.message} (retrying)`;
      await new Promise((ok) => setTimeout(ok, 1000));
    }
  }
}

async function stats() {
  for (;;) {
    await new Promise((ok) => setTimeout(ok, 1000));
    let server = "";
    try {
      const s = await (await fetch("api/stats", { cache: "no-store" })).json();
      server = ` · stitcher ${s.frames_per_s.toFixed(1)} fps · latency ${s.latency_ms.toFixed(0)} ms · ${s.connections} conn`;
    } catch (e) { server = " · server unreachable"; }
    const n = streamTimes.length;
    const sfps = n > 1 ? (1000 * (n - 1)) / (streamTimes[n - 1] - streamTimes[0]) : 0;
    info.textContent = `${state.transport} stream ${sfps.toFixed(1)} fps · view ${drawFps.toFixed(0)} fps${server}`;
  }
}

// Interaction.
let drag = null;
canvas.addEventListener("pointerdown", (e) => { drag = { x: e.clientX, y: e.clientY }; canvas.setPointerCapture(e.pointerId); });
canvas.addEventListener("pointerup", () => { drag = null; });
canvas.addEventListener("pointermove", (e) => {
  if (!drag) return;
  const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
  drag = { x: e.clientX, y: e.clientY };
  const degPerPx = (state.mode === "fisheye" ? state.fishFov : state.fov) / canvas.clientHeight;
  const clamp = (v, a, b) => Math.max(a, Math.min(b, v));
  if (state.mode === "perspective") {
    state.yaw += dx * degPerPx; state.pitch = clamp(state.pitch + dy * degPerPx, -89.9, 89.9);
  } else if (state.mode === "fisheye") {
    state.fishYaw += dx * degPerPx; state.fishPitch = clamp(state.fishPitch + dy * degPerPx, -90, 90);
  } else if (state.mode === "equirect") {
    state.panYaw += (dx / canvas.clientWidth) * 360 / state.panZoom;
  } else {
    state.orbitYaw -= dx * 0.4; state.orbitPitch = clamp(state.orbitPitch + dy * 0.4, -89, 89);
  }
});
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  const k = Math.exp(e.deltaY * 0.001);
  if (state.mode === "perspective") state.fov = Math.max(10, Math.min(150, state.fov * k));
  else if (state.mode === "fisheye") state.fishFov = Math.max(30, Math.min(360, state.fishFov * k));
  else if (state.mode === "equirect") state.panZoom = Math.max(1, Math.min(8, state.panZoom / k));
  else state.orbitDist = Math.max(0.2, Math.min(20, state.orbitDist * k));
}, { passive: false });
for (const b of document.querySelectorAll("button[data-mode]")) {
  b.addEventListener("click", () => {
    state.mode = b.dataset.mode;
    for (const o of document.querySelectorAll("button[data-mode]")) o.classList.toggle("on", o === b);
  });
}
document.getElementById("cells").addEventListener("change", (e) => { state.cells = e.target.checked; });

(async () => {
  if (!gl) return;
  try {
    setup();
    const rig = await (await fetch("api/rig", { cache: "no-store" })).json();
    buildRig(rig);
    state.rig = rig;
    document.title = `hemicam — ${rig.name} live`;
  } catch (e) {
    fail(`viewer: ${e.message}`);
    return;
  }
  requestAnimationFrame(draw);
  if (!(await playVideo())) pump();
  stats();
})();
