// The page of `marionette web`: the drawing area sends pointer events (with their own time stamps) to the
// server, which streams them to the robot; everything the robot says comes back as messages handled here.
"use strict";

const $ = (id) => document.getElementById(id);
// Every message from the server, in order (for the browser test and for anyone debugging the page).
// Each carries `received_at` (performance.now()), and the pen-ups' times are kept, to measure the delays.
const messages = [];
window.marionetteMessages = messages;
window.marionettePenUps = [];

let hello = { area: 320, step_ms: 16, report_every: 0 };
let state = { phase: "busy", can_undo: false, recall: false, demo: 0 };
let ws = null;
let stroke = null; // { id, raw: [[x, y]] } while the pen is down
let pending = []; // events not sent yet
let flushTimer = null;
let lastStroke = []; // the last stroke as the learner saw it (data pixels)
const names = new Map(); // concept id -> name (the memory panel's, and names typed for new concepts)
let askedName = null; // the new concept whose name was asked
let camera = { concept: null, frames: [] }; // the performance the camera shows

// --- the connection -------------------------------------------------------------------------------------

function connect() {
  const token = new URLSearchParams(location.search).get("token");
  const url = `ws://${location.host}/ws` + (token ? `?token=${encodeURIComponent(token)}` : "");
  ws = new WebSocket(url);
  ws.onopen = () => setConn("connected", true);
  ws.onclose = () => {
    setConn("disconnected: retrying…", false);
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    m.received_at = performance.now();
    messages.push(m);
    handle(m);
  };
}

function setConn(text, on) {
  $("conn").textContent = text;
  $("conn").className = on ? "on" : "off";
}

function send(m) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(m));
}

// --- drawing ----------------------------------------------------------------------------------------------

const area = $("area");

// An event's position in data pixels: the area, whatever its size on screen, is hello.area pixels wide.
function toData(e) {
  const r = area.getBoundingClientRect();
  const k = hello.area / r.width;
  return [(e.clientX - r.left) * k, (e.clientY - r.top) * k];
}

function add(e) {
  const [x, y] = toData(e);
  pending.push([x, y, e.timeStamp]);
  stroke.raw.push([x, y]);
}

function flush() {
  clearTimeout(flushTimer);
  flushTimer = null;
  if (pending.length) send({ type: "points", points: pending });
  pending = [];
}

area.addEventListener("pointerdown", (e) => {
  if (state.phase !== "draw" || stroke) return;
  e.preventDefault();
  area.setPointerCapture(e.pointerId);
  stroke = { id: e.pointerId, raw: [] };
  lastStroke = [];
  $("early").innerHTML = "";
  $("guess").textContent = "";
  $("notice").textContent = "";
  clearPerform();
  send({ type: "begin" });
  add(e);
  flush();
  requestAnimationFrame(drawArea);
});

area.addEventListener("pointermove", (e) => {
  if (!stroke || e.pointerId !== stroke.id) return;
  // Browsers coalesce moves into one event per frame; the events it stands for carry their own times.
  const all = e.getCoalescedEvents ? e.getCoalescedEvents() : [];
  for (const c of all.length ? all : [e]) add(c);
  if (!flushTimer) flushTimer = setTimeout(flush, 30);
  requestAnimationFrame(drawArea);
});

function penUp(e) {
  if (!stroke || e.pointerId !== stroke.id) return;
  add(e);
  flush();
  send({ type: "end" });
  window.marionettePenUps.push(performance.now());
  lastStroke = stroke.raw;
  stroke = null;
  setPhase("busy");
  drawArea();
}
area.addEventListener("pointerup", penUp);
area.addEventListener("pointercancel", penUp);

function sizeCanvas(c) {
  const r = c.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  if (c.width !== Math.round(r.width * dpr)) {
    c.width = Math.round(r.width * dpr);
    c.height = Math.round(r.height * dpr);
  }
  const ctx = c.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return [ctx, r.width, r.height];
}

function drawArea() {
  const [ctx, w] = sizeCanvas(area);
  ctx.clearRect(0, 0, w, w);
  const k = w / hello.area;
  const pts = stroke ? stroke.raw : lastStroke;
  ctx.lineWidth = 3;
  ctx.lineCap = ctx.lineJoin = "round";
  ctx.strokeStyle = "#2d3a4a";
  ctx.beginPath();
  pts.forEach(([x, y], i) => (i ? ctx.lineTo(x * k, y * k) : ctx.moveTo(x * k, y * k)));
  ctx.stroke();
}

function drawResampled(points) {
  const [ctx, w] = sizeCanvas(area);
  const k = w / hello.area;
  ctx.fillStyle = "#d08a1e";
  for (const [x, y] of points) {
    ctx.beginPath();
    ctx.arc(x * k, y * k, 2, 0, 2 * Math.PI);
    ctx.fill();
  }
}

// --- paths the models generate ------------------------------------------------------------------------------

// Draws `path` (its first `upto` points) fitted into a w×h box.
function drawPath(ctx, path, w, h, upto, color, width) {
  if (!path.length) return;
  let [x0, y0, x1, y1] = [Infinity, Infinity, -Infinity, -Infinity];
  for (const [x, y] of path) {
    x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y);
  }
  const pad = Math.max(4, w * 0.1);
  const s = Math.min((w - 2 * pad) / Math.max(x1 - x0, 1e-6), (h - 2 * pad) / Math.max(y1 - y0, 1e-6));
  const ox = (w - s * (x1 - x0)) / 2, oy = (h - s * (y1 - y0)) / 2;
  ctx.strokeStyle = color;
  ctx.lineWidth = width;
  ctx.lineCap = ctx.lineJoin = "round";
  ctx.beginPath();
  path.slice(0, upto).forEach(([x, y], i) => {
    const px = ox + (x - x0) * s, py = oy + (y - y0) * s;
    i ? ctx.lineTo(px, py) : ctx.moveTo(px, py);
  });
  ctx.stroke();
  return [ox + (path[Math.min(upto, path.length) - 1][0] - x0) * s, oy + (path[Math.min(upto, path.length) - 1][1] - y0) * s];
}

let animation = 0;
function clearPerform() {
  animation++;
  const [ctx, w, h] = sizeCanvas($("perform"));
  ctx.clearRect(0, 0, w, h);
}

// The robot performs: the hand moves along the path its model generates, one frame per data step.
function perform(path) {
  const id = ++animation;
  const start = performance.now();
  const c = $("perform");
  function frame(now) {
    if (id !== animation) return;
    const [ctx, w, h] = sizeCanvas(c);
    ctx.clearRect(0, 0, w, h);
    // The whole path faintly, the part performed so far over it.
    drawPath(ctx, path, w, h, path.length, "#c8d3e0", 2);
    const upto = Math.min(path.length, 1 + Math.floor((now - start) / hello.step_ms));
    const hand = drawPath(ctx, path, w, h, upto, "#1d5fa8", 4);
    if (hand) {
      ctx.fillStyle = "#c33";
      ctx.beginPath();
      ctx.arc(hand[0], hand[1], 7, 0, 2 * Math.PI);
      ctx.fill();
    }
    if (upto < path.length) requestAnimationFrame(frame);
  }
  frame(start);
}

// --- the camera's view of the hand ---------------------------------------------------------------------------

// The hand's track of the current performance as the camera sees it (image pixels, y down), fitted into the
// view with the same scale on both axes, the hand where the newest frame saw it.
function drawCamera() {
  const [ctx, w, h] = sizeCanvas($("camera"));
  ctx.clearRect(0, 0, w, h);
  const f = camera.frames;
  ctx.fillStyle = "#9aa7b8";
  ctx.font = "11px system-ui";
  const label = camera.concept == null ? "" : names.get(camera.concept) || `concept ${camera.concept}`;
  if (label) ctx.fillText(`performing “${label}” · ${f.length} frames`, 6, 14);
  if (!f.length) return;
  const path = f.map((p) => [p[1], p[2]]);
  const hand = drawPath(ctx, path, w, h, path.length, "#7fc4ff", 2.5);
  ctx.fillStyle = "#ff7a5c";
  ctx.beginPath();
  ctx.arc(hand[0], hand[1], 6, 0, 2 * Math.PI);
  ctx.fill();
}

function showBabbling(m) {
  $("babble").hidden = false;
  const name = names.get(m.concept) || `concept ${m.concept}`;
  const steps = m.goals + m.practice_rounds;
  $("babblebar").value = m.done ? 1 : steps && m.goals ? (m.goals_done + m.practised) / steps : 0;
  const left = m.left_s == null ? "" : ` · about ${Math.round(m.left_s)} s left`;
  $("babbletext").textContent = m.done
    ? `Babbling for “${name}” is done: ${m.reached} of ${m.goals} goals reached in ${m.robot_seconds.toFixed(0)} s of robot time; it can perform it now.`
    : m.goals
      ? `Babbling for “${name}”: ${m.reached} of ${m.goals} goals reached (${m.goals_done} tried), practice ${m.practised} of ${m.practice_rounds}, ${m.robot_seconds.toFixed(0)} s of robot time${left}.`
      : `Babbling for “${name}”: the robot starts to learn how to move its hand along it…`;
}

// --- the memory panel ----------------------------------------------------------------------------------------

function thumbnail(path, cls) {
  const c = document.createElement("canvas");
  c.className = cls;
  const dpr = window.devicePixelRatio || 1;
  c.width = c.height = 44 * dpr;
  const ctx = c.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  drawPath(ctx, path, 44, 44, path.length, cls === "proto" ? "#1d5fa8" : "#b06a00", 2);
  return c;
}

function showMemory(m) {
  const wmLtm = m.history[m.history.length - 1] || [0, 0];
  $("counts").textContent =
    `${m.concepts.length} concepts · WM ${wmLtm[0]} · LTM ${wmLtm[1]} · ` +
    `${m.demos_seen} demonstrations learned · ${m.punishments} punishments this session`;
  for (const c of m.concepts) names.set(c.id, c.name);
  const box = $("concepts");
  box.replaceChildren();
  for (const c of m.concepts) {
    const d = document.createElement("div");
    d.className = "concept";
    d.dataset.name = c.name;
    const head = document.createElement("div");
    head.innerHTML = `<span class="name"></span> <span class="n"></span>`;
    head.querySelector(".name").textContent = c.name;
    head.querySelector(".n").textContent = `LTM ${c.prototypes.length} · WM ${c.exemplars.length}`;
    d.append(head);
    for (const p of c.prototypes) d.append(thumbnail(p.path, "proto"));
    for (const p of c.exemplars) d.append(thumbnail(p.path, "exem"));
    box.append(d);
  }
  chart(m.history);
}

// WM and LTM sizes after each demonstration of the session (the paper's Figure 6).
function chart(history) {
  const [ctx, w, h] = sizeCanvas($("chart"));
  ctx.clearRect(0, 0, w, h);
  const top = Math.max(1, ...history.flat());
  const x = (i) => 24 + (i / Math.max(1, history.length - 1)) * (w - 30);
  const y = (v) => h - 14 - (v / top) * (h - 24);
  ctx.fillStyle = "#666";
  ctx.font = "10px system-ui";
  ctx.fillText(String(top), 2, y(top) + 4);
  ctx.fillText("0", 2, y(0) + 4);
  ctx.fillText(`demonstrations this session: ${history.length - 1}`, 24, h - 2);
  [[0, "#d08a1e"], [1, "#1d5fa8"]].forEach(([k, color]) => {
    ctx.strokeStyle = color;
    ctx.lineWidth = 2;
    ctx.beginPath();
    history.forEach((v, i) => (i ? ctx.lineTo(x(i), y(v[k])) : ctx.moveTo(x(i), y(v[k]))));
    ctx.stroke();
  });
}

// --- what the server says --------------------------------------------------------------------------------------

function setPhase(phase) {
  state.phase = phase;
  $("judge").hidden = phase !== "judge" && phase !== "new";
  $("nameform").hidden = phase !== "name";
  area.classList.toggle("wait", phase !== "draw");
  $("undo").disabled = !(phase === "draw" && state.can_undo);
  $("status").textContent = {
    draw: state.recall
      ? "Recall mode: draw a sign; the robot recognises it and performs what it means."
      : `Draw a sign in the box (demonstration ${state.demo + 1}).`,
    busy: "The robot is thinking…",
    judge: "Does the robot's guess mean what you drew? Yes or No (keys Y / N).",
    new: "Is it a new concept? Yes, or No to let the robot guess (keys Y / N).",
    name: "Name the new concept.",
    stopped: "The session stopped (see below); the server ends. Start it again with --resume to go on.",
  }[phase];
  if (phase === "name") $("name").focus();
}

function handle(m) {
  switch (m.type) {
    case "hello":
      hello = m;
      $("link").textContent = `device ${m.link} · memory ${m.memory}` + (m.record ? ` · recording ${m.record}` : "");
      $("cameraview").hidden = !m.camera;
      drawArea();
      break;
    case "state":
      state = m;
      $("recall").checked = m.recall;
      // A stroke being drawn keeps its pen; the phase applies after it.
      if (!stroke) setPhase(m.phase);
      break;
    case "early": {
      const margin = m.margin == null ? "" : `, ahead by ${m.margin.toFixed(2)}`;
      $("early").innerHTML = `the robot's guess after ${m.frames} frames: <b></b>${margin}`;
      $("early").querySelector("b").textContent = m.name || "none yet";
      break;
    }
    case "stroke":
      lastStroke = m.points.map((p) => [p[0], p[1]]);
      drawArea();
      drawResampled(m.points);
      if (m.settled != null) {
        $("early").append(` — it settled at ${Math.round(100 * m.settled)} % of the stroke`);
      }
      break;
    case "guess":
      $("guess").textContent = `The robot guesses “${m.name}”` + (m.performed ? " and performs it." : ".");
      perform(m.path);
      break;
    case "performing":
      if (m.start || camera.concept !== m.concept) camera = { concept: m.concept, frames: [] };
      camera.frames.push(...m.frames);
      drawCamera();
      break;
    case "babbling":
      showBabbling(m);
      break;
    case "ask_new":
      $("guess").textContent = "The robot knows none of its concepts in this sign. Is it a new one?";
      clearPerform();
      break;
    case "ask_name":
      askedName = m.concept;
      $("guess").textContent = "The robot does not know this sign yet.";
      $("name").value = "";
      break;
    case "learned":
      $("notice").textContent = `Learned as “${m.name}”.`;
      break;
    case "undone":
      $("notice").textContent = `Demonstration ${m.demo + 1} was taken back.`;
      lastStroke = [];
      clearPerform();
      drawArea();
      break;
    case "recognised":
      $("guess").textContent =
        m.concept != null ? `The robot recognises “${m.name}”.`
        : m.unknown ? "The robot knows none of its concepts in this sign."
        : "The robot knows no concept yet.";
      perform(m.path);
      break;
    case "memory":
      showMemory(m);
      break;
    case "notice":
      $("notice").textContent = m.text;
      break;
    case "failed":
      // Kept on the page after the server has gone: the person must see why the robot stopped.
      stroke = null;
      setPhase("stopped");
      $("notice").textContent = m.text;
      break;
  }
}

// --- the person's answers ------------------------------------------------------------------------------------------

function answer(yes) {
  if (state.phase !== "judge" && state.phase !== "new") return;
  send({ type: "answer", yes });
  setPhase("busy");
}
$("yes").addEventListener("click", () => answer(true));
$("no").addEventListener("click", () => answer(false));
$("nameform").addEventListener("submit", (e) => {
  e.preventDefault();
  if (state.phase !== "name") return;
  if (askedName != null) names.set(askedName, $("name").value.trim());
  send({ type: "name", name: $("name").value });
});
$("undo").addEventListener("click", () => send({ type: "undo" }));
$("recall").addEventListener("change", (e) => send({ type: "mode", recall: e.target.checked }));
document.addEventListener("keydown", (e) => {
  if (e.target instanceof HTMLInputElement && e.target.type === "text") return;
  const k = e.key.toLowerCase();
  if (k === "y") answer(true);
  else if (k === "n") answer(false);
  else if (k === "u" && state.phase === "draw" && state.can_undo) send({ type: "undo" });
});

connect();
