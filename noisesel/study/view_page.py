"""The page that :func:`noisesel.study.view.write_view` fills: HTML, CSS and the script that animates the scene.

``/*THREE*/`` becomes three.js and ``/*DATA*/`` the scene's JSON (:func:`noisesel.study.view.scene_data`).
The page's content security policy allows no network request at all, so a page that tried one would fail
loudly (a console error) rather than fetch.  ``#t=6.5`` in the address opens the page paused at 6.5 s, and
``window.noisesel`` offers ``seek(t)``, ``play()``, ``pause()`` and ``state()`` to tests and to users'
scripts; the element ``#state`` holds ``state()`` as JSON after every frame.
"""

PAGE = r"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src data: blob:; connect-src data: blob:">
<title>noisesel view</title>
<style>
body{margin:0;font:13px system-ui,sans-serif;background:#f4f4f8;overflow:hidden}
#hud{position:absolute;left:8px;top:8px;background:#fffd;padding:6px 8px;border-radius:4px;max-width:330px}
#hud h1{font-size:14px;margin:0 0 4px}
.gauge{display:flex;align-items:center;gap:4px;margin:2px 0}
.bar{height:8px;background:#ddd;width:120px;position:relative}
.bar i{position:absolute;left:0;top:0;bottom:0;background:#3a3}
.bar b{position:absolute;top:-2px;bottom:-2px;width:2px;background:#000}
#bottom{position:absolute;left:0;right:0;bottom:0;background:#fffe;padding:4px 8px}
#controls{display:flex;gap:8px;align-items:center}
#scrub{flex:1}
canvas.plot{display:block;width:100%;height:90px}
#state{display:none}
</style></head><body>
<div id="hud"><h1 id="title"></h1><div id="legend"></div><div id="gauges"></div></div>
<div id="bottom">
<div id="controls"><button id="play">play</button>
<label>speed <select id="speed"><option>0.25</option><option>0.5</option><option selected>1</option><option>2</option><option>4</option></select></label>
<span id="clock">0.000 s</span><input id="scrub" type="range" min="0" max="0" value="0" step="1"></div>
<canvas id="marks" class="plot" style="height:14px"></canvas>
<canvas id="plot" class="plot"></canvas></div>
<pre id="state"></pre>
<script>/*THREE*/</script>
<script>
(function () {
"use strict";
const D = /*DATA*/;
const u8 = s => { const b = atob(s), u = new Uint8Array(b.length); for (let i = 0; i < b.length; i++) u[i] = b.charCodeAt(i); return u; };
const f32 = s => new Float32Array(u8(s).buffer);
const P = f32(D.poses), G = f32(D.ghost), W = f32(D.weights), OM = f32(D.omega), ERR = f32(D.error);
const HEARD = u8(D.heard);
const N = D.n, M = D.m, K = D.parts_per_agent, F = D.frames, L = D.links.length;
const palette = [0x1f77b4, 0xff7f0e, 0x2ca02c, 0xd62728, 0x9467bd, 0x8c564b, 0xe377c2, 0x7f7f7f, 0xbcbd22, 0x17becf];

const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f4f8);
scene.add(new THREE.HemisphereLight(0xffffff, 0x555555, 1.0));
const sun = new THREE.DirectionalLight(0xffffff, 0.7); sun.position.set(3, -4, 6); scene.add(sun);
const span = Math.max(0.3, ...D.bases.map(b => Math.hypot(b[0], b[1]))) + D.reach;
const grid = new THREE.GridHelper(2 * span + 1, 20, 0xbbbbbb, 0xdddddd); grid.rotation.x = Math.PI / 2; scene.add(grid);
const camera = new THREE.PerspectiveCamera(40, innerWidth / innerHeight, 0.01, 100 * span);
camera.up.set(0, 0, 1); camera.position.set(1.2 * span, -1.7 * span, 1.3 * span); camera.lookAt(0, -0.15 * span, 0.2 * D.reach);
const renderer = new THREE.WebGLRenderer({antialias: true, preserveDrawingBuffer: true});
renderer.setPixelRatio(1); renderer.setSize(innerWidth, innerHeight); document.body.prepend(renderer.domElement);
const controls = new THREE.TrackballControls(camera, renderer.domElement); controls.target.set(0, -0.15 * span, 0.2 * D.reach);

// the geometries, built once and shared by every copy
const meshGeo = {};
for (const key in D.meshes) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(f32(D.meshes[key].v), 3));
  g.setIndex(new THREE.BufferAttribute(new Uint32Array(u8(D.meshes[key].f).buffer), 1));
  g.computeVertexNormals(); meshGeo[key] = g;
}
const unitCyl = new THREE.CylinderGeometry(1, 1, 1, 16);
function geometryOf(spec) {
  if (spec.kind === "mesh") return meshGeo[spec.mesh];
  if (spec.kind === "box") return new THREE.BoxGeometry(...spec.size);
  if (spec.kind === "cylinder") return new THREE.CylinderGeometry(spec.r, spec.r, spec.h, 20).rotateX(Math.PI / 2);
  if (spec.kind === "link") return unitCyl;
  return new THREE.SphereGeometry(spec.r === null ? 0.07 * D.reach : spec.r, 16, 12);
}
const linkRadius = Math.max(0.01, 0.04 * D.reach);
function makeArm(color, ghost) {
  const mat = new THREE.MeshStandardMaterial({color: color, roughness: 0.6, metalness: 0.1,
                                              transparent: ghost, opacity: ghost ? 0.25 : 1.0, depthWrite: !ghost});
  return D.parts.map(spec => { const o = new THREE.Mesh(geometryOf(spec), mat); o.userData.spec = spec; scene.add(o); return o; });
}
const arms = [], ghosts = [];
for (let a = 0; a < N; a++) { arms.push(makeArm(palette[a % 10], false)); ghosts.push(makeArm(0x444444, true)); }
// a sphere at each base: its colour is the agent's noise level against the threshold
const noiseBalls = D.bases.map(b => { const s = new THREE.Mesh(new THREE.SphereGeometry(0.12 * D.reach, 20, 14),
  new THREE.MeshStandardMaterial({color: 0x33aa33})); s.position.set(b[0], b[1], -0.02); scene.add(s); return s; });
// the leader, at the centre, and its links to the followers that hear it
const leaderBall = new THREE.Mesh(new THREE.SphereGeometry(0.15 * D.reach, 20, 14), new THREE.MeshStandardMaterial({color: 0x222222}));
scene.add(leaderBall);
const LINK_Z = 0.05;
function bar(a, b, color) {  // a thin cylinder from a to b
  const m = new THREE.Mesh(unitCyl, new THREE.MeshBasicMaterial({color: color}));
  const va = new THREE.Vector3(...a), vb = new THREE.Vector3(...b), d = vb.clone().sub(va);
  m.position.copy(va.clone().add(vb).multiplyScalar(0.5)); m.scale.set(0.01 * D.reach, d.length(), 0.01 * D.reach);
  m.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), d.clone().normalize()); scene.add(m); return m;
}
D.leader_links.forEach((b, i) => { if (b > 0) bar([0, 0, LINK_Z], [D.bases[i][0], D.bases[i][1], LINK_Z], 0x222222); });
// each link i-j is two halves: the half at sender j shows the weight j's joints receive
const halves = D.links.map(([i, j]) => {
  const bi = D.bases[i], bj = D.bases[j], mid = [(bi[0] + bj[0]) / 2, (bi[1] + bj[1]) / 2, LINK_Z];
  return bar([bj[0], bj[1], LINK_Z], mid, 0x33aa33);
});

const weightColor = w => new THREE.Color().setHSL(0.33 * Math.max(0, Math.min(1, w)), 0.8, 0.45);
function place(objs, buf, a, f) {
  for (let k = 0; k < K; k++) {
    const o = ((f * N + a) * K + k) * 8, m = objs[k];
    m.position.set(buf[o], buf[o + 1], buf[o + 2]); m.quaternion.set(buf[o + 3], buf[o + 4], buf[o + 5], buf[o + 6]);
    if (m.userData.spec.kind === "link") m.scale.set(linkRadius, Math.max(buf[o + 7], 1e-6), linkRadius);
  }
}
const xi = D.xi;
let frame = 0, playing = false, speed = 1, last = null, tNow = 0;
const state = {t: 0, frame: 0, links: {}, noise: []};
function setFrame(f) {
  frame = Math.max(0, Math.min(F - 1, f)); tNow = D.t[frame];
  for (let a = 0; a < N; a++) { place(arms[a], P, a, frame); place(ghosts[a], G, a, frame); }
  state.links = {};
  D.links.forEach(([i, j], l) => {
    const w = W[frame * L + l], heard = HEARD[frame * L + l] > 0, h = halves[l];
    h.visible = heard; h.material.color.copy(weightColor(w)); h.scale.x = h.scale.z = (0.008 + 0.03 * w) * D.reach;
    state.links[(j + 1) + "->" + (i + 1)] = {weight: w, heard: heard, color: "#" + h.material.color.getHexString()};
  });
  state.noise = [];
  for (let a = 0; a < N; a++) {
    let worst = 0;
    for (let k = 0; k < M; k++) { const w = OM[(frame * N + a) * M + k]; worst = Math.max(worst, xi ? w / xi[k] : w); }
    noiseBalls[a].material.color.set(xi ? (worst > 1 ? 0xd62728 : 0x33aa33) : 0x888888);
    state.noise.push(worst);
  }
  state.t = tNow; state.frame = frame;
  document.getElementById("scrub").value = frame;
  document.getElementById("clock").textContent = tNow.toFixed(3) + " s";
  gauges(); drawPlot(); renderer.render(scene, camera);
  document.getElementById("state").textContent = JSON.stringify(state);
}
function gauges() {
  const el = document.getElementById("gauges"); let html = "";
  for (let a = 0; a < N; a++) {
    html += '<div class="gauge"><span style="width:58px">agent ' + (a + 1) + "</span>";
    for (let k = 0; k < M && k < 7; k++) {
      const w = OM[(frame * N + a) * M + k], x = xi ? xi[k] : 1, full = Math.min(1, w / (2 * x));
      html += '<span class="bar" style="width:' + Math.floor(120 / Math.min(M, 7)) + 'px"><i style="width:' + (100 * full).toFixed(0) +
              "%;background:" + (w > x ? "#d62728" : "#3a3") + '"></i>' + (xi ? '<b style="left:50%"></b>' : "") + "</span>";
    }
    html += "</div>";
  }
  el.innerHTML = html;
}
const plot = document.getElementById("plot"), marks = document.getElementById("marks");
function drawPlot() {
  for (const c of [plot, marks]) { c.width = c.clientWidth; c.height = c.clientHeight; }
  const g = plot.getContext("2d"), w = plot.width, h = plot.height, T0 = D.t[0], T1 = D.t[F - 1] || 1;
  let lo = 0, hi = 0; for (let i = 0; i < ERR.length; i++) { lo = Math.min(lo, ERR[i]); hi = Math.max(hi, ERR[i]); }
  const X = t => (t - T0) / (T1 - T0 || 1) * (w - 40) + 30, Y = v => h - 8 - (v - lo) / ((hi - lo) || 1) * (h - 16);
  g.clearRect(0, 0, w, h); g.fillStyle = "#000"; g.fillText("agent " + D.focus + ": q - q0 (rad)", 34, 10);
  for (let k = 0; k < M; k++) {
    g.strokeStyle = "#" + palette[k % 10].toString(16).padStart(6, "0"); g.beginPath();
    for (let f = 0; f < F; f++) { const x = X(D.t[f]), y = Y(ERR[f * M + k]); f ? g.lineTo(x, y) : g.moveTo(x, y); }
    g.stroke();
  }
  g.strokeStyle = "#000"; g.beginPath(); g.moveTo(X(tNow), 0); g.lineTo(X(tNow), h); g.stroke();
  const m = marks.getContext("2d"); m.clearRect(0, 0, marks.width, marks.height);
  for (const e of D.events) { m.fillStyle = e.kind === "noise step" ? "#1f77b4" : "#ff7f0e"; m.fillRect(X(e.t) - 1, 0, 2, marks.height); }
}
function tick(now) {
  if (playing) {
    if (last !== null) {
      const t = tNow + speed * (now - last) / 1000;
      let f = frame; while (f < F - 1 && D.t[f + 1] <= t) f++;
      if (f >= F - 1) playing = false;
      if (f !== frame) setFrame(f); else tNow = t;
    }
    last = now;
  } else last = null;
  controls.update(); renderer.render(scene, camera); requestAnimationFrame(tick);
}
const frameAt = t => { let f = 0; while (f < F - 1 && D.t[f + 1] <= t + 1e-9) f++; return f; };
document.getElementById("title").textContent = D.name + " / " + D.variant + " (" + D.robot + ", " + N + " followers)";
document.getElementById("legend").innerHTML = (D.per_link ? "link halves: the weight the receiver at the far end gives the sender at this end" :
  "link halves: the weight the sender at this end receives on average") + " (green 1, red 0; gone: not heard); " +
  "base spheres and bars: noise level " + (xi ? "against &xi; (the tick)" : "") + "; grey ghosts: the leader; timeline: blue noise steps, orange selection events";
const scrub = document.getElementById("scrub"); scrub.max = F - 1;
scrub.oninput = () => { playing = false; setFrame(+scrub.value); };
document.getElementById("play").onclick = () => { playing = !playing; if (frame >= F - 1) setFrame(0); };
document.getElementById("speed").onchange = e => { speed = +e.target.value; };
addEventListener("resize", () => { camera.aspect = innerWidth / innerHeight; camera.updateProjectionMatrix(); renderer.setSize(innerWidth, innerHeight); setFrame(frame); });
window.noisesel = {seek: t => { playing = false; setFrame(frameAt(t)); }, play: () => { playing = true; }, pause: () => { playing = false; },
                   state: () => JSON.parse(JSON.stringify(state))};
const m = /t=([0-9.]+)/.exec(location.hash);
setFrame(m ? frameAt(parseFloat(m[1])) : 0);
requestAnimationFrame(tick);
})();
</script></body></html>
"""
