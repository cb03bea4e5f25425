// Experimenter page, workspace and studies cards: scan the workspace (simulated or uploaded
// cameras) and show the detections over the images; browse finished simulation studies.
import { api, el, fmt, token } from "./experimenter.shared.js";

const $ = (id) => document.getElementById(id);

function say(text, bad = false) { const m = $("msg"); m.textContent = text; m.classList.toggle("bad", bad); }

function showScan(result) {
  const rows = Object.entries(result.objects).map(([name, p]) =>
    el("tr", { "data-object": name }, el("td", {}, name),
      ...p.map((v) => el("td", {}, fmt(1000 * v, 1)))));
  $("scan-objects").tBodies[0].replaceChildren(...rows);
  $("scan-missing").textContent = result.missing.length ? `not seen: ${result.missing.join(", ")}` : "every object located";
  const bust = Date.now();
  $("scan-images-out").replaceChildren(...result.images.map((src, i) =>
    el("img", { src: `${src}?v=${bust}`, alt: `camera ${i + 1} with detections` })));
  say(`scene updated from ${result.cameras.length} cameras`);
}

async function scanSimulated() {
  const seed = Number($("scan-seed").value || 0);
  say("scanning…");
  showScan(await api(`/api/workspace/scan/simulated?seed=${seed}`, { method: "POST" }));
}

async function scanUploaded() {
  const form = new FormData();
  for (const f of $("scan-cams").files) form.append("cameras", f);
  for (const f of $("scan-images").files) form.append("images", f);
  for (const f of $("scan-depths").files) form.append("depths", f);
  say("scanning…");
  const r = await fetch("/api/workspace/scan", {
    method: "POST", body: form, headers: { Authorization: `Bearer ${token()}` },
  });
  const body = await r.json();
  if (!r.ok) throw new Error(typeof body.detail === "string" ? body.detail : JSON.stringify(body.detail));
  showScan(body);
}

async function loadStudies() {
  const list = await api("/api/studies");
  const keep = $("study-select").value;
  $("study-select").replaceChildren(el("option", { value: "" }, list.length ? "—" : "no finished study yet"),
    ...list.map((s) => el("option", { value: s.name }, s.name)));
  if (list.some((s) => s.name === keep)) $("study-select").value = keep;
  return list;
}

async function showStudy(list) {
  const name = $("study-select").value;
  const study = list.find((s) => s.name === name);
  if (!study) { $("study-report").textContent = ""; $("study-plots").replaceChildren(); return; }
  $("study-report").textContent = study.has_report ? await api(`/api/studies/${name}/report.md`) : "";
  $("study-plots").replaceChildren(...study.plots.map((p) =>
    el("img", { src: `/api/studies/${name}/${p}.png`, alt: p, title: p })));
}

const guard = (fn) => async () => { try { await fn(); } catch (e) { say(e.message, true); } };
let studies = [];
$("scan-sim").addEventListener("click", guard(scanSimulated));
$("scan-upload").addEventListener("click", guard(scanUploaded));
$("study-refresh").addEventListener("click", guard(async () => { studies = await loadStudies(); await showStudy(studies); }));
$("study-select").addEventListener("change", guard(() => showStudy(studies)));
guard(async () => { studies = await loadStudies(); })();
