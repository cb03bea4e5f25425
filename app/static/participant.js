// Participant's tablet: whatever the session's schedule says is due now (consent first, the
// instruments of the block just ended, the once-per-session and end-of-session ones), from the
// experimenter page's link or QR code: participant.html?session=ID#token=<the session's token>.
import { api, askToken, el, query } from "./experimenter.shared.js";

const $ = (id) => document.getElementById(id);
const sessionId = query.get("session");
const answers = {};  // slot key -> item -> value
const keyOf = (d) => `${d.questionnaire}|${d.block || ""}`;

function scale(k, item) {
  const buttons = [];
  for (let v = item.min; v <= item.max; v++) {
    buttons.push(el("button", { type: "button", "aria-pressed": "false", "data-value": v, onclick: (ev) => {
      answers[k][item.id] = v;
      for (const b of buttons) b.setAttribute("aria-pressed", b === ev.currentTarget ? "true" : "false");
    } }, v));
  }
  return el("div", { class: "scale", style: `grid-template-columns: repeat(${buttons.length}, 1fr)` }, buttons);
}

function slider(k, item) {
  const out = el("output", {}, "—");
  const input = el("input", { type: "range", min: item.min, max: item.max, step: item.step || 1,
    value: (item.min + item.max) / 2, oninput: (ev) => { answers[k][item.id] = Number(ev.target.value); out.textContent = ev.target.value; } });
  return el("div", {}, input, out);
}

function choice(k, item) {
  const buttons = item.options.map((o, i) => el("button", { type: "button", "aria-pressed": "false", "data-value": o,
    onclick: (ev) => {
      answers[k][item.id] = o;
      for (const b of buttons) b.setAttribute("aria-pressed", b === ev.currentTarget ? "true" : "false");
    } }, item.option_labels[i] || o));
  return el("div", { class: "choice" }, buttons);
}

function ranking(k, item, options) {
  const order = [...options];
  answers[k][item.id] = [...order];
  const list = el("ol", { class: "ranking" });
  const draw = () => {
    list.replaceChildren(...order.map((p, i) => el("li", { "data-value": p }, el("span", {}, p),
      el("button", { type: "button", "aria-label": `move ${p} up`, disabled: i === 0, onclick: () => move(i, -1) }, "↑"),
      el("button", { type: "button", "aria-label": `move ${p} down`, disabled: i === order.length - 1, onclick: () => move(i, 1) }, "↓"))));
    answers[k][item.id] = [...order];
  };
  const move = (i, d) => { [order[i], order[i + d]] = [order[i + d], order[i]]; draw(); };
  draw();
  return list;
}

function consent(k, item) {
  return el("label", { class: "consent" }, el("input", { type: "checkbox", onchange: (ev) => {
    answers[k][item.id] = ev.target.checked ? true : undefined; } }), " I agree");
}

function render(d, inst) {
  const k = keyOf(d);
  answers[k] = {};
  const questions = inst.items.map((item) => {
    const input = { scale, slider, choice, consent }[item.type]?.(k, item)
      ?? (item.type === "ranking" ? ranking(k, item, d.options)
        : el("textarea", { maxlength: item.max_length, oninput: (ev) => { answers[k][item.id] = ev.target.value; } }));
    const anchors = item.anchors ? el("div", { class: "anchors" }, el("span", {}, item.anchors[0]), el("span", {}, item.anchors[1])) : "";
    return el("div", { class: "question", "data-q": inst.id, "data-item": item.id },
      el("div", { class: "label" }, item.label, item.required ? "" : " (optional)"), input, anchors);
  });
  const after = d.block ? ` · after “${d.block}”` : "";
  return el("fieldset", { "data-questionnaire": inst.id, "data-block": d.block || "" },
    el("legend", {}, el("h2", {}, inst.title + after)),
    el("p", { class: inst.id === "consent" ? "msg consent-text" : "msg" }, inst.description), questions);
}

let instruments = [];

async function show() {
  const due = (await api(`/api/sessions/${sessionId}/due`)).filter((d) => d.state === "due");
  const consentFirst = due.filter((d) => d.when === "before");
  const now = consentFirst.length ? consentFirst : due;
  if (!now.length) {
    $("title").textContent = "Thank you!";
    $("intro").textContent = "Nothing to answer right now. The experimenter will tell you when.";
    $("form").replaceChildren(el("button", { type: "button", onclick: () => show().catch(fail) }, "Check again"));
    return;
  }
  $("title").textContent = consentFirst.length ? "Before we start" : "How did it feel?";
  $("intro").textContent = "Answer every question, then press Send.";
  $("form").replaceChildren(...now.map((d) => render(d, instruments.find((q) => q.id === d.questionnaire))),
    el("button", { class: "primary", type: "submit" }, "Send"));
  $("form").onsubmit = (ev) => { ev.preventDefault(); send(now).catch(fail); };
}

async function send(now) {
  document.querySelectorAll(".question.invalid").forEach((q) => q.classList.remove("invalid"));
  for (const d of now) {
    if (d.sent) continue;
    try {
      await api(`/api/sessions/${sessionId}/responses`, { method: "POST",
        body: { paradigm: d.block, questionnaire: d.questionnaire, answers: answers[keyOf(d)] } });
      d.sent = true;
    } catch (e) {
      const fields = Array.isArray(e.detail) ? e.detail.map((x) => x.loc.at(-1)) : [];
      for (const f of fields) document.querySelector(`fieldset[data-block="${d.block || ""}"] .question[data-q="${d.questionnaire}"][data-item="${f}"]`)?.classList.add("invalid");
      $("msg").textContent = fields.length ? `Please answer: ${fields.join(", ")}` : e.message;
      $("msg").classList.add("bad");
      return;
    }
  }
  $("msg").classList.remove("bad");
  $("msg").textContent = "Thank you! Your answers are saved.";
  await show();
}

function fail(e) { $("msg").textContent = e.message; $("msg").classList.add("bad"); }

async function main() {
  if (!sessionId) { $("intro").textContent = "Open this page from the experimenter's link or QR code."; return; }
  if (askToken("This form needs the token of its link (ask the experimenter):")) return;
  instruments = await api("/api/questionnaires");
  await show();
}

main().catch(fail);
