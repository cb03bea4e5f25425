// Replay of a recorded trial from samples.csv: tip path, desired point and cubes over time,
// drawn from above and from the side (base frame, z down; the side view shows height), and
// each camera's video at the slider's time (the frame on show is the last one at or before it).
import { api, el, fmt, query, token } from "./experimenter.shared.js";
import { showTokenPage } from "./token.page.js";
import { capFrames } from "./view.frame.js";

const $ = (id) => document.getElementById(id);
const trialId = query.get("trial");
let rows = [], col = {}, trial = null, timer = null;
const whole = new Map(); // each view's Path2D of the whole tip path

// rows stay split lines, read by column index: an object per row with 60 named fields took
// seconds for a long trial (35,000 samples), before anything was drawn
function parse(text) {
  const lines = text.trim().split("\n");
  col = Object.fromEntries(lines[0].split(",").map((c, i) => [c, i]));
  return lines.slice(1).map((l) => l.split(","));
}
const num = (r, k) => Number(r[col[k]]);
const str = (r, k) => r[col[k]];

function draw(k) {
  const scene = trial.scene;
  const n = scene.items.length;
  const views = [["top", (r, p) => [num(r, `${p}_x`), num(r, `${p}_y`)]],
                 ["side", (r, p) => [num(r, `${p}_x`), scene.table_z - num(r, `${p}_z`)]]];
  for (const [id, proj] of views) {
    const c = $(id), g = c.getContext("2d"), W = c.width, H = c.height;
    const half = 0.3, sx = (x) => W / 2 + (x / half) * (W / 2);
    const sy = id === "top" ? (y) => H / 2 + (y / half) * (H / 2) : (h) => H - 20 - (h / 0.4) * (H - 40);
    g.clearRect(0, 0, W, H);
    g.strokeStyle = "#445"; g.beginPath();
    if (id === "side") { g.moveTo(0, sy(0)); g.lineTo(W, sy(0)); } else { g.moveTo(W / 2, 0); g.lineTo(W / 2, H); g.moveTo(0, H / 2); g.lineTo(W, H / 2); }
    g.stroke();
    scene.targets.forEach((t) => { g.strokeStyle = t.color; g.lineWidth = 2; g.beginPath();
      if (id === "top") g.arc(sx(t.xy[0]), sy(t.xy[1]), (scene.target_radius / half) * (W / 2), 0, 7);
      else { g.moveTo(sx(t.xy[0]) - 10, sy(0)); g.lineTo(sx(t.xy[0]) + 10, sy(0)); }
      g.stroke(); });
    // the whole path faint (where the trial goes, built once per view), the part up to the
    // slider solid
    const path = (upto) => {
      const p = new Path2D();
      for (let i = 0; i <= upto; i++) { const [x, y] = proj(rows[i], "tip"); i ? p.lineTo(sx(x), sy(y)) : p.moveTo(sx(x), sy(y)); }
      return p;
    };
    if (!whole.has(id)) whole.set(id, path(rows.length - 1));
    g.lineWidth = 2;
    g.strokeStyle = "rgba(59, 130, 246, 0.22)"; g.stroke(whole.get(id));
    g.strokeStyle = "#3b82f6"; g.stroke(path(k));
    const r = rows[k];
    for (let i = 1; i <= n; i++) {
      const [x, y] = proj(r, `item${i}`); const s = (scene.cube_size / half) * (W / 2);
      g.fillStyle = scene.items[i - 1].color; g.fillRect(sx(x) - s / 2, sy(y) - s / 2, s, s);
    }
    const [dx, dy] = proj(r, "desired"); g.strokeStyle = "#f59e0b"; g.beginPath(); g.arc(sx(dx), sy(dy), 6, 0, 7); g.stroke();
    const [tx, ty] = proj(r, "tip"); g.fillStyle = "#1e3a8a"; g.strokeStyle = "#fff"; g.lineWidth = 1.5;
    g.beginPath(); g.arc(sx(tx), sy(ty), 5, 0, 7); g.fill(); g.stroke();
  }
  seekVideos(num(rows[k], "t") - num(rows[0], "t"));
  const r = rows[k];
  $("clock").textContent = `${fmt(num(r, "t"), 2)} s`;
  $("readout").replaceChildren(...[["phase", str(r, "phase")], ["item", str(r, "item")],
    ["paradigm", str(r, "paradigm")], ["gripper", str(r, "gripper") === "1" ? "on" : "off"],
    ["holding", str(r, "holding") || "—"],
    ["force N", fmt(Math.hypot(num(r, "force_x"), num(r, "force_y"), num(r, "force_z")), 2)]]
    .flatMap(([k2, v]) => [el("dt", {}, k2), el("dd", {}, v)]));
}

// The cameras' video: each file's pts are the trial's times, listed per frame by the server,
// so the frame at trial time t is the last frame whose time is at or before it. A seek waits
// for the one before it ("seeked"), so a slider dragged or played fast never queues seeks.
const cams = [];
function frameAt(times, t) {
  let lo = 0, hi = times.length - 1;
  if (hi < 0 || t < times[0]) return 0;
  while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (times[mid] <= t) lo = mid; else hi = mid - 1; }
  return lo;
}
function seekVideos(t) {
  for (const c of cams) {
    c.want = frameAt(c.times, t);
    if (!c.video.seeking) applySeek(c);
  }
}
function applySeek(c) {
  if (!c.ready || c.want === c.shown) return;
  c.shown = c.want;
  c.video.dataset.frame = String(c.want);
  // a hair past the frame's own time: the browser shows the frame whose interval holds it
  c.asked = c.times[c.want] + 1e-3;
  c.video.currentTime = c.asked;
}
// Chromium now and then puts a seek elsewhere than asked (clamped to a duration it has not
// finished working out): the seek is asked again, a few times at most, and only a seek that
// landed where asked marks its frame as shown
function seeked(c) {
  if (Math.abs(c.video.currentTime - c.asked) < 5e-4) {
    c.retries = 0;
    c.video.dataset.shown = c.video.dataset.frame;
  } else if (c.retries++ < 5) c.shown = -1;
  applySeek(c);
}
async function loadVideos() {
  const list = await api(`/api/trials/${trialId}/video`);
  if (!list.length) return;
  $("video-card").hidden = false;
  const dropped = list.reduce((n, c) => n + c.dropped, 0);
  $("video-note").textContent = dropped ? `(${dropped} frames dropped while recording)` : "";
  for (const info of list) {
    const video = el("video", { muted: true, playsinline: true, preload: "auto", "data-camera": info.camera,
      "aria-label": `camera ${info.camera} at the slider's time` });
    $("videos").append(el("figure", {}, video, el("figcaption", {}, info.camera)));
    const c = { video, times: info.times, want: 0, shown: -1, asked: 0, retries: 0, ready: false };
    cams.push(c);
    video.addEventListener("seeked", () => seeked(c));
    // fetched with the token (a <video src> cannot send it), played from memory
    const blob = await (await api(`/api/trials/${trialId}/video/${encodeURIComponent(info.camera)}`, { raw: true })).blob();
    video.addEventListener("loadeddata", () => { c.ready = true; applySeek(c); }, { once: true });
    video.src = URL.createObjectURL(blob);
  }
  seekVideos(num(rows[Number($("time").value)], "t") - num(rows[0], "t"));
}

// The 3D view follows the slider while a replay is on (at most ~10 requests per second).
let replay3d = false, seekTimer = null;
function seek3d() {
  if (!replay3d || seekTimer) return;
  seekTimer = setTimeout(async () => {
    seekTimer = null;
    const r = rows[Number($("time").value)];
    const t = num(r, "t") - num(rows[0], "t");
    try { await api("/api/replay", { method: "PUT", body: { t } }); } catch (e) { $("msg").textContent = e.message; }
  }, 100);
}

async function show3d() {
  const health = await api("/api/health");
  if (!health.view) throw new Error("the 3D view is off (sgm serve --viser-port 0)");
  const view = await api("/api/view");  // the view's page for this token, on this port
  await api(`/api/trials/${trialId}/replay`, { method: "POST" });
  replay3d = true;
  const frame = $("view3d");
  if (!frame.src) { capFrames(frame); frame.src = view.path; }
  $("view3d-card").hidden = false;
  seek3d();
}

async function main() {
  if (!token()) { showTokenPage({ why: "This replay needs the experimenter's token" }); return; }
  if (!trialId) { $("msg").textContent = "open with ?trial=ID"; return; }
  trial = await api(`/api/trials/${trialId}`);
  $("title").textContent = `· trial ${trial.id} · ${trial.paradigm} · ${trial.status}`;
  const secs = trial.metrics?.execution_time_s;
  $("msg").textContent = `loading the recording${secs ? ` (${fmt(secs, 0)} s of samples)` : ""}…`;
  rows = parse(await api(`/api/trials/${trialId}/samples.csv`));
  $("msg").textContent = "";
  if (!rows.length) { $("msg").textContent = "this trial has no samples"; return; }
  $("time").max = rows.length - 1;
  $("time").addEventListener("input", (ev) => { draw(Number(ev.target.value)); seek3d(); });
  $("show3d").addEventListener("click", () => show3d().catch((e) => { $("msg").textContent = e.message; }));
  $("live3d").addEventListener("click", async () => {
    await api("/api/replay", { method: "DELETE" }); replay3d = false; $("view3d-card").hidden = true;
  });
  $("play").addEventListener("click", () => {
    if (timer) { clearInterval(timer); timer = null; $("play").textContent = "Play"; return; }
    $("play").textContent = "Pause";
    const step = Math.max(1, Math.round(rows.length / 600));
    timer = setInterval(() => {
      const k = Math.min(rows.length - 1, Number($("time").value) + step);
      $("time").value = k; draw(k); seek3d();
      if (k === rows.length - 1) { clearInterval(timer); timer = null; $("play").textContent = "Play"; }
    }, 20);
  });
  draw(0);
  await loadVideos();
}

main().catch((e) => {
  if (e.status === 401 || e.status === 403) showTokenPage({ why: `This replay needs the experimenter's token (${e.message})` });
  else $("msg").textContent = e.message;
});
