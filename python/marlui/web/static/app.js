// MARLUI web UI: one episode per tab (session id in sessionStorage); every click goes to the
// server, which logs it, lets the interface agent adapt the UI and answers with the new state.
"use strict";

const $ = (id) => document.getElementById(id);
const KEY = "marlui-session";
let config = null;
let state = null;
let busy = false;

const COLOURS = {
  red: "#dc2626", blue: "#2563eb", white: "#f9fafb", orange: "#f97316", pink: "#ec4899",
};
const TASK_NAMES = { character_creation: "Character creation", photo_menu: "Photo editing (menu)" };

async function api(method, path, body) {
  const opts = { method, headers: {} };
  // the server takes a POST only as JSON (Content-Type: application/json) from this origin
  if (method !== "GET") {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body === undefined ? {} : body);
  }
  const r = await fetch(path, opts);
  let data = null;
  try { data = await r.json(); } catch (e) { data = { error: `HTTP ${r.status}` }; }
  if (!r.ok) {
    const err = new Error((data && data.error) || `HTTP ${r.status}`);
    err.status = r.status;
    throw err;
  }
  return data;
}

function valueOf(label) { return label.includes(":") ? label.split(":").slice(1).join(":") : label; }

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v;
    else if (k.startsWith("data-")) e.setAttribute(k, String(v));
    else e[k] = v;
  }
  for (const c of children) if (c !== null && c !== undefined) e.append(c);
  return e;
}

function swatch(value) {
  const c = COLOURS[value];
  return c ? el("span", { class: "swatch", style: `background:${c}` }) : null;
}

// --- previews -------------------------------------------------------------------------------
const SVG = "http://www.w3.org/2000/svg";
function svg(tag, attrs) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, String(v));
  return e;
}

function characterPreview(values) {
  const need = ["shoes", "shirt", "glasses", "backpack", "dance"];
  if (!need.every((k) => k in values)) return null;
  const root = svg("svg", { viewBox: "0 0 100 100", role: "img", "aria-label": "character" });
  const col = (v) => COLOURS[v] || "#999";
  root.append(svg("rect", { x: 22, y: 34, width: 16, height: 26, rx: 3, fill: col(values.backpack), stroke: "#0006" }));
  const arms = {
    "hip hop": [[40, 36, 26, 20], [60, 36, 74, 20]],
    break: [[40, 36, 24, 40], [60, 36, 70, 58]],
    silly: [[40, 36, 28, 28], [60, 36, 76, 44]],
  }[values.dance] || [[40, 36, 30, 56], [60, 36, 70, 56]];
  for (const [x1, y1, x2, y2] of arms) {
    root.append(svg("line", { x1, y1, x2, y2, stroke: "#e0ac69", "stroke-width": 5, "stroke-linecap": "round" }));
  }
  root.append(svg("rect", { x: 38, y: 32, width: 24, height: 30, rx: 4, fill: col(values.shirt), stroke: "#0006" }));
  root.append(svg("line", { x1: 45, y1: 62, x2: 42, y2: 85, stroke: "#374151", "stroke-width": 6 }));
  root.append(svg("line", { x1: 55, y1: 62, x2: 58, y2: 85, stroke: "#374151", "stroke-width": 6 }));
  root.append(svg("ellipse", { cx: 40, cy: 88, rx: 7, ry: 3.5, fill: col(values.shoes), stroke: "#0008" }));
  root.append(svg("ellipse", { cx: 60, cy: 88, rx: 7, ry: 3.5, fill: col(values.shoes), stroke: "#0008" }));
  root.append(svg("circle", { cx: 50, cy: 20, r: 10, fill: "#f1c27d", stroke: "#0005" }));
  if (values.glasses === "reading") {
    root.append(svg("circle", { cx: 46, cy: 19, r: 3, fill: "none", stroke: "#111", "stroke-width": 1.2 }));
    root.append(svg("circle", { cx: 54, cy: 19, r: 3, fill: "none", stroke: "#111", "stroke-width": 1.2 }));
    root.append(svg("line", { x1: 49, y1: 19, x2: 51, y2: 19, stroke: "#111", "stroke-width": 1.2 }));
  } else if (values.glasses === "goggles") {
    root.append(svg("rect", { x: 40, y: 16, width: 20, height: 6, rx: 3, fill: "#f59e0b", stroke: "#111" }));
  } else if (values.glasses === "diving") {
    root.append(svg("rect", { x: 41, y: 14, width: 18, height: 11, rx: 4, fill: "#67e8f9aa", stroke: "#0e7490", "stroke-width": 1.5 }));
  }
  const t = svg("text", { x: 50, y: 98, "text-anchor": "middle", "font-size": 7, fill: "#374151" });
  t.textContent = `dance: ${values.dance}`;
  root.append(t);
  return root;
}

function photoPreview(values) {
  const need = ["filter", "text", "sticker", "size", "orientation"];
  if (!need.every((k) => k in values)) return null;
  const img = el("div", { class: "img" }, el("div", { class: "sun" }), el("div", { class: "hill" }));
  img.style.filter = { sepia: "sepia(1)", gray: "grayscale(1)" }[values.filter] || "none";
  const scale = { small: 0.6, medium: 0.8, large: 1 }[values.size] || 1;
  const flip = { "flipped horizontal": "scaleX(-1)", "flipped vertical": "scaleY(-1)" }[values.orientation] || "";
  img.style.transform = `scale(${scale}) ${flip}`;
  if (values.text !== "none") img.append(el("div", { class: "caption", textContent: values.text }));
  if (values.sticker !== "none") {
    const s = svg("svg", { viewBox: "0 0 20 20", class: "sticker", width: 30, height: 30 });
    s.setAttribute("style", "position:absolute;top:6%;right:8%");
    if (values.sticker === "cactus") {
      s.append(svg("rect", { x: 8, y: 3, width: 4, height: 16, rx: 2, fill: "#15803d" }));
      s.append(svg("rect", { x: 3, y: 7, width: 3, height: 7, rx: 1.5, fill: "#15803d" }));
      s.append(svg("rect", { x: 14, y: 5, width: 3, height: 7, rx: 1.5, fill: "#15803d" }));
    } else {
      s.append(svg("circle", { cx: 10, cy: 12, r: 6, fill: "#fff", stroke: "#a855f7" }));
      s.append(svg("polygon", { points: "8,7 12,7 10,0", fill: "#ec4899" }));
    }
    img.append(s);
  }
  return el("div", { class: "photo" }, img);
}

// --- rendering ------------------------------------------------------------------------------
function renderAttrs(list, which) {
  const ul = $(which);
  ul.replaceChildren();
  const values = {};
  for (const a of state.attributes) {
    const label = which === "goal" ? a.goal_label : a.current_label;
    const v = valueOf(label);
    values[a.name] = v;
    ul.append(el("li", {
      "data-attr": a.index, "data-label": label, "data-match": a.match,
    }, el("span", { class: "name", textContent: a.name }),
    el("span", { class: "value" }, swatch(v), v)));
  }
  const preview = state.task === "character_creation" ? characterPreview(values) : photoPreview(values);
  $(`${which}-preview`).replaceChildren(...(preview ? [preview] : []));
}

function slotButton(s) {
  const b = el("button", {
    type: "button", class: "slot",
    "data-slot": s.slot, "data-element": s.element, "data-label": s.label, "data-kind": s.kind,
  });
  if (s.kind === "item" || s.kind === "state") {
    const [attr] = s.label.split(":");
    const v = valueOf(s.label);
    b.append(el("span", { class: "attr", textContent: attr }), el("span", { class: "val" }, swatch(v), v));
  } else {
    b.textContent = s.label;
  }
  b.disabled = busy || state.done;
  b.addEventListener("click", () => click(s.slot));
  return b;
}

function renderUI() {
  const ui = $("ui");
  ui.replaceChildren();
  if (state.task === "character_creation") {
    ui.className = "toolbar";
    $("ui-title").textContent = "Toolbar";
    for (const s of state.slots) {
      ui.append(s.element === null ? el("div", { class: "slot empty", "data-slot": s.slot }) : slotButton(s));
    }
  } else {
    ui.className = "menu";
    $("ui-title").textContent = "Menu";
    const n = state.n_attr;
    ui.style.gridTemplateColumns = `repeat(${n}, 1fr)`;
    for (const s of state.slots) {
      if (s.element === null) continue;
      const b = slotButton(s);
      if (s.kind === "menu") {
        b.style.gridColumn = String(s.slot + 1);
        b.style.gridRow = "1";
        b.setAttribute("data-open", String(state.open === s.slot));
      } else {
        b.style.gridColumn = String((state.open ?? 0) + 1);
        b.style.gridRow = String(s.slot - n + 2);
      }
      ui.append(b);
    }
  }
}

function render() {
  document.body.dataset.state = busy ? "busy" : state.done ? "done" : "ready";
  document.body.dataset.clicks = String(state.clicks);
  document.body.dataset.episode = String(state.episode);
  $("task-select").value = state.task;
  $("interface-select").value = state.interface;
  $("clicks").textContent = String(state.clicks);
  $("max-clicks").textContent = ` / ${state.max_clicks}`;
  $("tasks-done").textContent = String(state.counts.tasks_done);
  $("successes").textContent = String(state.counts.successes);
  $("episode").textContent = String(state.episode);
  $("instructions").textContent = state.task === "character_creation"
    ? "Make the character on the right look like the goal: click items in the toolbar; “Next” shows the next page of items."
    : "Edit the photo until it matches the goal: open a menu, then pick a setting.";
  renderAttrs(state.attributes, "goal");
  renderAttrs(state.attributes, "current");
  renderUI();
  const done = $("done");
  done.hidden = !state.done;
  done.classList.toggle("fail", state.done && !state.success);
  if (state.done) {
    $("done-text").textContent = state.success
      ? `Done in ${state.clicks} clicks.`
      : `Out of clicks (${state.clicks}).`;
  }
  $("session-info").textContent = `session ${state.session.slice(0, 8)} · seed ${state.seed}`;
}

async function run(fn) {
  if (busy) return;
  busy = true;
  if (state) render();
  try {
    state = await fn();
    sessionStorage.setItem(KEY, state.session);
    $("status").textContent = "";
  } catch (e) {
    $("status").textContent = e.message;
    if (e.status === 409 && state) {
      try { state = await api("GET", `/api/state?session=${encodeURIComponent(state.session)}`); } catch (e2) { /* keep */ }
    }
  } finally {
    busy = false;
    if (state) render();
  }
}

function click(slot) {
  run(() => api("POST", "/api/click", { session: state.session, slot, step: state.clicks }));
}

function nextTask() {
  if (!state) return;
  // read the choices before run() re-renders the selects from the current state
  const body = {
    session: state.session, task: $("task-select").value, interface: $("interface-select").value,
  };
  run(() => api("POST", "/api/next", body));
}

function fillSelects() {
  const ts = $("task-select");
  ts.replaceChildren(...config.tasks.map((t) => el("option", { value: t, textContent: TASK_NAMES[t] || t })));
  const is = $("interface-select");
  is.replaceChildren(...config.interfaces.map((i) => el("option", {
    value: i.name, textContent: i.name, title: i.description,
  })));
}

async function init() {
  config = await api("GET", "/api/config");
  fillSelects();
  $("next-task").addEventListener("click", nextTask);
  $("skip").addEventListener("click", nextTask);
  $("task-select").addEventListener("change", nextTask);
  $("interface-select").addEventListener("change", nextTask);
  const params = new URLSearchParams(location.search);
  const saved = sessionStorage.getItem(KEY);
  await run(async () => {
    if (saved) {
      try { return await api("GET", `/api/state?session=${encodeURIComponent(saved)}`); } catch (e) { /* new one */ }
    }
    const body = {};
    if (params.get("task")) body.task = params.get("task");
    if (params.get("interface")) body.interface = params.get("interface");
    return api("POST", "/api/session", body);
  });
}

init().catch((e) => { $("status").textContent = `cannot reach the server: ${e.message}`; });
