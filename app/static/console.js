// The operator's console: keyboard and gamepad in, state out, over /ws/operator (protocol v1,
// docs/protocol.md). Commands stream at a steady 50 Hz while connected so the server's
// watchdog stays quiet; a dropped link reconnects with exponential backoff.

const SEND_HZ = 50;
const PING_MS = 1000;
const $ = (id) => document.getElementById(id);

// -- token: from ?token= (kept for this tab, removed from the address bar, as Jupyter does) --
const params = new URLSearchParams(location.search);
if (params.get("token")) {
  sessionStorage.setItem("sgm-token", params.get("token"));
  params.delete("token");
  const q = params.toString();
  history.replaceState(null, "", location.pathname + (q ? `?${q}` : ""));
}
const token = sessionStorage.getItem("sgm-token") || "";

const ui = {
  ws: null, welcome: null, state: null, connected: false, role: null, seq: 0, backoff: 500,
  takeover: false, gripper: false, grasped: false, rtt: null, held: new Set(), device: "keyboard",
  padButtons: [], lastError: "",
};
window.sgm = ui; // for the browser tests and for curious experimenters

// -- connection ------------------------------------------------------------------------------
function wsUrl(role) {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const q = new URLSearchParams({ token });
  if (role === "operator" && ui.takeover) q.set("takeover", "1");
  return `${proto}//${location.host}/ws/${role}?${q}`;
}

function connect(role = "operator") {
  setConn("warn", "connecting…");
  const ws = new WebSocket(wsUrl(role));
  ui.ws = ws;
  ws.onmessage = (ev) => onFrame(JSON.parse(ev.data), role);
  ws.onclose = (ev) => {
    if (ui.ws !== ws) return;
    ui.connected = false;
    if (ev.code === 4401) { setConn("bad", "wrong or missing token"); message(
      "Open the console with the URL that sgm serve printed (…/?token=…).", true); return; }
    if (ev.code === 4409 && role === "operator") {
      // the slot is taken (or was taken from us): watch as an observer, offer to take over
      $("takeover").hidden = false;
      ui.takeover = false;
      setTimeout(() => connect("observer"), 100);
      return;
    }
    setConn("bad", "offline — reconnecting");
    setTimeout(() => connect(ui.role || role), ui.backoff);
    ui.backoff = Math.min(ui.backoff * 2, 8000);
  };
}

function onFrame(msg, role) {
  switch (msg.type) {
    case "welcome":
      ui.welcome = msg; ui.role = msg.role; ui.connected = true; ui.backoff = 500;
      ui.takeover = false;
      $("takeover").hidden = msg.role === "operator";
      setConn("ok", msg.role === "operator" ? "driving" : "observing");
      $("role").textContent = `${msg.access} · ${msg.rate_hz} Hz`;
      setupParadigms(msg);
      setupView(msg);
      message("");
      break;
    case "state": onState(msg); break;
    case "pong": ui.rtt = performance.now() - msg.t; $("rtt").textContent = ui.rtt.toFixed(1); break;
    case "reset": setButtons(false, false); message("trial reset"); break;
    case "error":
      ui.lastError = msg.code;
      if (msg.code === "operator_busy") message("Another operator is driving: you are watching. Take over to drive.");
      else if (msg.code === "taken_over") message("Another console took over; you are watching now.", true);
      else message(`${msg.code}: ${msg.message}`, true);
      break;
  }
}

function setConn(state, text) { const el = $("conn"); el.dataset.state = state; el.textContent = text; }
function message(text, bad = false) { const el = $("message"); el.textContent = text; el.classList.toggle("bad", bad); }

// -- state readouts --------------------------------------------------------------------------
const fmt = (x, d = 1) => (x === null || x === undefined ? "—" : Number(x).toFixed(d));

function onState(s) {
  ui.state = s;
  $("phase").textContent = s.phase;
  $("item").textContent = `${s.item} of ${ui.welcome ? ui.welcome.scene.items.length : 2}`;
  $("distance").textContent = fmt(s.distance * 1000, 0);
  const f = Math.hypot(...s.force);
  $("force").textContent = fmt(f, 2);
  $("forcebar").style.width = `${Math.min(100, (f / 7) * 100)}%`;
  $("holding").textContent = s.holding === null ? "nothing" : `item ${s.holding}`;
  $("tip").textContent = s.tip.map((v) => fmt(v * 1000, 0)).join(", ") + " mm";
  $("paradigm-now").textContent = `${s.paradigm} · α ${s.alpha.map((a) => a.toFixed(2)).join(" ")}`;
  $("tick").textContent = s.tick;
  $("rate").textContent = fmt(s.loop.rate_hz, 0);
  $("late").textContent = fmt(s.loop.lateness_ms, 2);
  $("missed").textContent = s.loop.missed;
  const wd = $("wd");
  wd.dataset.state = s.watchdog ? "warn" : "ok";
  wd.textContent = s.watchdog ? "holding still" : "live";
  if (ui.role === "observer") setButtons(s.gripper, s.grasped, false);
  if (document.activeElement !== $("preset")) $("preset").value = s.paradigm in (ui.welcome?.paradigms || {}) ? s.paradigm : "";
}

// -- 3D view and paradigms -------------------------------------------------------------------
function setupView(w) {
  if (!w.viser_port) { $("viser").hidden = true; $("noview").hidden = false; return; }
  const src = `${location.protocol}//${location.hostname}:${w.viser_port}/`;
  if ($("viser").src !== src) $("viser").src = src;
  $("viser").hidden = false; $("noview").hidden = true;
}

function setupParadigms(w) {
  const sel = $("preset");
  sel.replaceChildren(new Option("blended (custom)", ""),
    ...Object.keys(w.paradigms).map((slug, i) => new Option(`${i + 1} · ${slug}`, slug)));
  $("guidance").replaceChildren(...w.guidance_modes.map((g) => new Option(g, g)));
  const can = w.can_set_paradigm;
  for (const id of ["preset", "ax", "ay", "az", "guidance", "apply", "reset"]) $(id).disabled = !can;
  $("paradigm-hint").textContent = can ? "Switches are live and bumpless (weights ramp over 0.5 s)."
    : "Paradigm switching needs the experimenter's token.";
  showParadigm(w.paradigm);
}

function showParadigm(p) {
  ["ax", "ay", "az"].forEach((id, i) => { $(id).value = p.alpha[i]; $(`${id}v`).textContent = Number(p.alpha[i]).toFixed(2); });
  $("guidance").value = p.guidance;
  $("preset").value = p.name in (ui.welcome?.paradigms || {}) ? p.name : "";
}

function send(obj) { if (ui.ws && ui.ws.readyState === WebSocket.OPEN) ui.ws.send(JSON.stringify(obj)); }

function setPreset(slug) {
  if (!ui.welcome?.can_set_paradigm || !(slug in ui.welcome.paradigms)) return;
  send({ type: "set_paradigm", paradigm: slug });
  showParadigm(ui.welcome.paradigms[slug]);
}

$("preset").addEventListener("change", (e) => setPreset(e.target.value));
for (const id of ["ax", "ay", "az"]) $(id).addEventListener("input", (e) => { $(`${id}v`).textContent = Number(e.target.value).toFixed(2); });
$("apply").addEventListener("click", () => send({ type: "set_paradigm",
  alpha: ["ax", "ay", "az"].map((id) => Number($(id).value)), guidance: $("guidance").value }));
$("reset").addEventListener("click", async () => {
  const r = await fetch("/api/reset", { method: "POST", headers: { "Content-Type": "application/json",
    Authorization: `Bearer ${token}` }, body: JSON.stringify({}) });
  if (!r.ok) message(`reset refused: ${(await r.json()).detail}`, true);
});
$("takeover").addEventListener("click", () => { ui.takeover = true; const old = ui.ws; ui.ws = null; old?.close(); connect("operator"); });

// -- buttons (levels) and keys ---------------------------------------------------------------
function setButtons(gripper, grasped, local = true) {
  ui.gripper = gripper; ui.grasped = grasped;
  $("gripper").setAttribute("aria-pressed", String(gripper));
  $("grasped").setAttribute("aria-pressed", String(grasped));
  if (local) sendCommand();
}
$("gripper").addEventListener("click", () => setButtons(!ui.gripper, ui.grasped));
$("grasped").addEventListener("click", () => setButtons(ui.gripper, !ui.grasped));

const STEER = { KeyW: [1, -1], KeyS: [1, 1], KeyA: [0, -1], KeyD: [0, 1], KeyF: [2, 1], KeyR: [2, -1] };

window.addEventListener("keydown", (e) => {
  if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
  if (e.key === "?") { toggleHelp(); return; }
  if (e.key === "Escape") { toggleHelp(false); return; }
  if (e.repeat) return;
  if (e.code in STEER) { ui.held.add(e.code); ui.device = "keyboard"; showKeys(); sendCommand(); e.preventDefault(); }
  else if (e.code === "KeyG") setButtons(!ui.gripper, ui.grasped);
  else if (e.code === "KeyH") setButtons(ui.gripper, !ui.grasped);
  else if (/^Digit[1-6]$/.test(e.code) && ui.welcome) setPreset(Object.keys(ui.welcome.paradigms)[Number(e.code.slice(5)) - 1]);
});
window.addEventListener("keyup", (e) => { if (ui.held.delete(e.code)) { showKeys(); sendCommand(); } });
window.addEventListener("blur", () => { ui.held.clear(); showKeys(); });

function showKeys() {
  $("keys").replaceChildren(...[...ui.held].map((c) => { const k = document.createElement("kbd"); k.textContent = c.slice(3); return k; }));
}

function keyboardVector() {
  const v = [0, 0, 0];
  for (const code of ui.held) { const [axis, sign] = STEER[code]; v[axis] += sign; }
  const fine = ui.shift ? 1 / 3 : 1;
  return v.map((x) => Math.max(-1, Math.min(1, x)) * fine);
}
window.addEventListener("keydown", (e) => { ui.shift = e.shiftKey; });
window.addEventListener("keyup", (e) => { ui.shift = e.shiftKey; });

// -- gamepad ---------------------------------------------------------------------------------
function gamepadVector() {
  const pads = navigator.getGamepads ? [...navigator.getGamepads()].filter(Boolean) : [];
  if (!pads.length) return null;
  const p = pads[0];
  const dz = ui.welcome?.mappings.gamepad.deadzone ?? 0.12;
  const ax = (i) => { const v = p.axes[i] || 0; return Math.abs(v) < dz ? 0 : v; };
  const trig = (i) => (p.buttons[i] ? p.buttons[i].value : 0);
  const v = [ax(0), ax(1), trig(7) - trig(6)];
  const pressed = p.buttons.map((b) => b.pressed);
  if (pressed[0] && !ui.padButtons[0]) setButtons(!ui.gripper, ui.grasped);
  if (pressed[1] && !ui.padButtons[1]) setButtons(ui.gripper, !ui.grasped);
  ui.padButtons = pressed;
  const active = v.some((x) => Math.abs(x) > 0);
  return active ? v.map((x) => Math.max(-1, Math.min(1, x))) : null;
}

// -- the steady command stream ---------------------------------------------------------------
function sendCommand() {
  if (!ui.connected || ui.role !== "operator") return;
  const pad = gamepadVector();
  const vector = pad ?? keyboardVector();
  ui.device = pad ? "gamepad" : "keyboard";
  $("device").textContent = ui.device;
  send({ type: "command", seq: ++ui.seq, t: performance.now(), device: ui.device, mode: "rate",
    vector, buttons: { gripper: ui.gripper, grasped: ui.grasped } });
}
setInterval(sendCommand, 1000 / SEND_HZ);
setInterval(() => send({ type: "ping", t: performance.now() }), PING_MS);

// -- help and theme --------------------------------------------------------------------------
function toggleHelp(show) { const h = $("help"); h.hidden = show === undefined ? !h.hidden : !show; }
$("help-btn").addEventListener("click", () => toggleHelp());
$("help-close").addEventListener("click", () => toggleHelp(false));
$("help").addEventListener("click", (e) => { if (e.target === $("help")) toggleHelp(false); });
const theme = localStorage.getItem("sgm-theme");
if (theme) document.documentElement.dataset.theme = theme;
$("theme").addEventListener("click", () => {
  const dark = getComputedStyle(document.documentElement).colorScheme !== "light";
  document.documentElement.dataset.theme = dark ? "light" : "dark";
  localStorage.setItem("sgm-theme", document.documentElement.dataset.theme);
});

connect("operator");
