// Participant's rating form, after each paradigm block (tablet: big buttons, TLX sliders).
// URL: participant.html?session=ID&paradigm=SLUG[&questionnaires=post-paradigm,nasa-tlx]
import { api, el, query } from "./experimenter.shared.js";

const $ = (id) => document.getElementById(id);
const sessionId = query.get("session");
const paradigm = query.get("paradigm");
const wanted = (query.get("questionnaires") || "post-paradigm,nasa-tlx").split(",");
const answers = {};  // questionnaire -> item -> value

function scale(q, item) {
  const buttons = [];
  for (let v = item.min; v <= item.max; v++) {
    buttons.push(el("button", { type: "button", "aria-pressed": "false", "data-value": v, onclick: (ev) => {
      answers[q][item.id] = v;
      for (const b of buttons) b.setAttribute("aria-pressed", b === ev.currentTarget ? "true" : "false");
    } }, v));
  }
  return el("div", { class: "scale", style: `grid-template-columns: repeat(${buttons.length}, 1fr)` }, buttons);
}

function slider(q, item) {
  const out = el("output", {}, "—");
  const input = el("input", { type: "range", min: item.min, max: item.max, step: item.step || 1,
    value: (item.min + item.max) / 2, oninput: (ev) => { answers[q][item.id] = Number(ev.target.value); out.textContent = ev.target.value; } });
  return el("div", {}, input, out);
}

function render(inst) {
  answers[inst.id] = {};
  const questions = inst.items.map((item) => {
    const input = item.type === "scale" ? scale(inst.id, item) : item.type === "slider" ? slider(inst.id, item)
      : el("textarea", { maxlength: item.max_length, oninput: (ev) => { answers[inst.id][item.id] = ev.target.value; } });
    const anchors = item.anchors ? el("div", { class: "anchors" }, el("span", {}, item.anchors[0]), el("span", {}, item.anchors[1])) : "";
    return el("div", { class: "question", "data-q": inst.id, "data-item": item.id },
      el("div", { class: "label" }, item.label, item.required ? "" : " (optional)"), input, anchors);
  });
  return el("fieldset", { "data-questionnaire": inst.id }, el("legend", {}, el("h2", {}, inst.title)),
    el("p", { class: "msg" }, inst.description), questions);
}

async function main() {
  if (!sessionId || !paradigm) { $("intro").textContent = "Open this page from the experimenter's link."; return; }
  const all = await api("/api/questionnaires");
  const chosen = wanted.map((id) => all.find((q) => q.id === id)).filter(Boolean);
  $("title").textContent = `How did “${paradigm}” feel?`;
  $("intro").textContent = "Answer every question, then press Send.";
  $("form").replaceChildren(...chosen.map(render),
    el("button", { class: "primary", type: "submit" }, "Send"));
  $("form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    document.querySelectorAll(".question.invalid").forEach((q) => q.classList.remove("invalid"));
    const sent = [];
    for (const inst of chosen) {
      if (inst.done) continue;
      try {
        await api(`/api/sessions/${sessionId}/responses`, { method: "POST",
          body: { paradigm, questionnaire: inst.id, answers: answers[inst.id] } });
        inst.done = true; sent.push(inst.id);
      } catch (e) {
        const fields = Array.isArray(e.detail) ? e.detail.map((d) => d.loc.at(-1)) : [];
        for (const f of fields) document.querySelector(`.question[data-q="${inst.id}"][data-item="${f}"]`)?.classList.add("invalid");
        $("msg").textContent = fields.length ? `Please answer: ${fields.join(", ")}` : e.message;
        $("msg").classList.add("bad");
        return;
      }
    }
    $("form").replaceChildren();
    $("msg").classList.remove("bad");
    $("msg").textContent = "Thank you! Your answers are saved.";
  });
}

main().catch((e) => { $("msg").textContent = e.message; $("msg").classList.add("bad"); });
