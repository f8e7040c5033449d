// teleolearn teaching page: plain JS, no build step.
// REST for commands (the reply says accepted or why not), one WebSocket for
// everything that happens (resumes after a drop without a reload).
"use strict";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const token = params.get("token") || sessionStorage.getItem("tl-token") || "";
if (token) sessionStorage.setItem("tl-token", token);
const clientId = sessionStorage.getItem("tl-client") ||
  (crypto.randomUUID ? crypto.randomUUID() : String(Math.random()).slice(2)).slice(0, 12);
sessionStorage.setItem("tl-client", clientId);
const myName = params.get("name") || localStorage.getItem("tl-name") || ("operator-" + clientId.slice(0, 4));

const tl = window.tl = {
  info: null, role: null, state: null, current: {}, lastStep: null, proposal: null, episode: null,
  episodeEnd: null, evaluation: null, weights: null, status: {}, health: {}, seat: null, trail: [],
  boot: null, seq: 0, ws: null, connected: false, reconnects: 0, frames: 0, lastError: "", robotPx: null,
  pending: false, lastFrameAt: 0,
};

// ---- REST -----------------------------------------------------------------
function headers() {
  return { "Authorization": "Bearer " + token, "X-Client-Id": clientId, "X-Operator": myName,
           "Content-Type": "application/json" };
}
async function api(method, path, body) {
  const r = await fetch(path, { method, headers: headers(), body: body === undefined ? undefined : JSON.stringify(body) });
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  return { status: r.status, ok: r.ok, data };
}

// ---- feedback -------------------------------------------------------------
let toastTimer = null;
function toast(text, kind = "info", ms = 4000) {
  const t = $("toast");
  t.textContent = text;
  t.className = "toast " + kind;
  t.hidden = false;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => { t.hidden = true; }, ms);
  if (kind === "error") tl.lastError = text;
}
function banner(text, kind = "") {
  const b = $("banner");
  if (!text) { b.hidden = true; return; }
  b.textContent = text;
  b.className = "banner " + kind;
  b.hidden = false;
}
function setConn(state, text) {
  const c = $("conn");
  c.dataset.state = state;
  c.querySelector("b").textContent = text;
}

// ---- driving --------------------------------------------------------------
async function drive(name, btn) {
  if (!tl.info) return;
  if (tl.role !== "operator") { toast("This link is view only: it cannot drive.", "error"); return; }
  if (tl.pending) return;
  const cur = tl.current || {};
  const body = { step: cur.step == null ? 0 : cur.step, action: name };
  if (cur.episode_id) body.episode_id = cur.episode_id;
  tl.pending = true;
  if (btn) btn.classList.add("sent");
  try {
    const r = await api("POST", "/api/command", body);
    if (r.ok) {
      toast(`${name} — step ${r.data.step}` + (r.data.decided_by === "override" ? " (override of the agent)" : ""), "ok", 1200);
    } else if (r.status === 409) {
      toast("Refused: " + (r.data && r.data.detail || "not accepted"), "error");
    } else if (r.status === 423) {
      toast(`Control is held by ${r.data.holder}.`, "error");
    } else {
      toast(`Not accepted (${r.status}): ` + (r.data && r.data.detail || ""), "error");
    }
  } catch (e) {
    toast("Not sent: the connection to the gateway is down.", "error");
  } finally {
    tl.pending = false;
    if (btn) setTimeout(() => btn.classList.remove("sent"), 150);
  }
}

for (const b of document.querySelectorAll(".drive button")) {
  b.addEventListener("click", () => drive(b.dataset.action, b));
}
const KEYS = { ArrowUp: "walk", w: "walk", ArrowLeft: "left", a: "left", ArrowRight: "right", d: "right" };
document.addEventListener("keydown", (e) => {
  if (e.target && (e.target.tagName === "SELECT" || e.target.tagName === "INPUT")) return;
  const name = KEYS[e.key];
  if (!name || e.repeat) return;
  e.preventDefault();
  drive(name, document.querySelector(`.drive button[data-action="${name}"]`));
});

for (const b of document.querySelectorAll("#controls button")) {
  b.addEventListener("click", async () => {
    try {
      const r = await api("POST", "/api/episode/" + b.dataset.op);
      if (r.ok) { toast(b.dataset.op + ": done", "ok", 1200); if (r.data.status) applyStatus(r.data.status); }
      else if (r.status === 423) toast(`Control is held by ${r.data.holder}.`, "error");
      else toast(`${b.dataset.op} refused: ` + (r.data && r.data.detail || r.status), "error");
    } catch (e) { toast("Not sent: the connection to the gateway is down.", "error"); }
  });
}
$("schedule").addEventListener("change", async (e) => {
  const r = await api("PUT", "/api/schedule", { mode: e.target.value });
  if (r.ok) toast("schedule: " + r.data.mode, "ok", 1500);
  else { toast("schedule refused: " + (r.data && r.data.detail || r.status), "error"); loadSchedule(); }
});
$("seat-btn").addEventListener("click", async () => {
  const yours = tl.seat && tl.seat.yours;
  const r = await api(yours ? "DELETE" : "POST", "/api/seat", yours ? undefined : { name: myName });
  if (r.ok) applySeat(r.data); else if (r.status === 423) toast(`Control is held by ${r.data.holder}.`, "error");
});
window.addEventListener("pagehide", () => {
  if (tl.seat && tl.seat.yours) {
    fetch("/api/seat", { method: "DELETE", headers: headers(), keepalive: true }).catch(() => {});
  }
});
async function loadSchedule() {
  try { const r = await api("GET", "/api/schedule"); if (r.ok) $("schedule").value = r.data.mode; } catch (e) {}
}

// ---- stream ---------------------------------------------------------------
let backoff = 250, pingTimer = null, watchdog = null;
function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const q = new URLSearchParams({ token, client_id: clientId });
  if (tl.boot) { q.set("since", String(tl.seq)); q.set("boot", tl.boot); }
  const ws = new WebSocket(`${proto}://${location.host}/ws?${q}`);
  tl.ws = ws;
  ws.onopen = () => { backoff = 250; };
  ws.onmessage = (ev) => {
    tl.lastFrameAt = Date.now();
    let f;
    try { f = JSON.parse(ev.data); } catch (e) { return; }
    onFrame(f);
  };
  ws.onclose = (ev) => {
    if (tl.ws !== ws) return;
    const was = tl.connected;
    tl.connected = false;
    clearInterval(pingTimer);
    if (ev.code === 4401) { setConn("lost", "bad token"); banner("This link's token is not valid. Open the URL printed by `make up`."); return; }
    setConn("lost", "reconnecting…");
    banner("Connection to the robot lost — reconnecting… (commands cannot be sent)");
    if (was) tl.reconnects += 1;
    setTimeout(connect, backoff);
    backoff = Math.min(backoff * 2, 4000);
  };
  ws.onerror = () => {};
}
function onFrame(f) {
  tl.frames += 1;
  if (typeof f.seq === "number" && f.kind !== "hello") tl.seq = Math.max(f.kind === "snapshot" ? f.seq : tl.seq, f.seq);
  switch (f.kind) {
    case "hello": {
      const d = f.data;
      tl.connected = true;
      if (d.boot !== tl.boot) tl.seq = 0;
      tl.boot = d.boot;
      setConn("live", d.resumed ? "live (resumed)" : "live");
      banner("");
      clearInterval(pingTimer);
      pingTimer = setInterval(() => { try { tl.ws.send("ping"); } catch (e) {} }, 10000);
      break;
    }
    case "snapshot": applySnapshot(f.data); break;
    case "state": applyState(f.data); break;
    case "event": applyEvent(f.data); break;
    case "health": tl.health = f.data.services; renderHealth(); break;
    case "weights": tl.weights = f.data; renderStats(); break;
    case "status": applyStatus(f.data); break;
    case "seat": refreshSeat(); break;
    case "pong": break;
  }
}
// A stream that goes silent (a half-open connection on a phone) is closed and reopened.
watchdog = setInterval(() => {
  if (tl.ws && tl.connected && Date.now() - tl.lastFrameAt > 25000) { try { tl.ws.close(); } catch (e) {} }
}, 5000);

function applySnapshot(s) {
  if (s.state) tl.state = s.state;  // a restarted gateway may not have seen the robot yet
  tl.current = s.current || {}; tl.episode = s.episode; tl.lastStep = s.last_step;
  tl.proposal = s.proposal; tl.episodeEnd = s.episode_end; tl.evaluation = s.evaluation; tl.weights = s.weights;
  tl.status = s.status || {}; tl.health = s.health || {}; if ((s.trail || []).length || !tl.trail.length) tl.trail = (s.trail || []).slice();
  applySeat(s.seat);
  renderAll();
}
function applyState(st) {
  tl.state = st;
  const p = st.pose, last = tl.trail[tl.trail.length - 1];
  if (!last || Math.hypot(p[0] - last[0], p[1] - last[1]) > 0.005) tl.trail.push([p[0], p[1]]);
  if (tl.trail.length > 4000) tl.trail.splice(0, tl.trail.length - 4000);
  draw(); renderPose();
}
function applyEvent(e) {
  switch (e.type) {
    case "episode_start":
      tl.episode = e; tl.trail = [[e.state.pose[0], e.state.pose[1]]]; tl.lastStep = null; tl.proposal = null;
      tl.current = { run_id: e.run_id, episode_id: e.episode_id, episode: e.episode, step: 0, who: null };
      applyState(e.state);
      break;
    case "turn":
      tl.current = { run_id: e.run_id, episode_id: e.episode_id, episode: e.episode, step: e.step, who: e.who };
      tl.proposal = null;
      break;
    case "proposal": tl.proposal = e; break;
    case "step":
      tl.lastStep = e; tl.proposal = null;
      if (tl.current.episode_id === e.episode_id) tl.current = Object.assign({}, tl.current, { step: e.step + 1, who: null });
      applyState(e.state);
      break;
    case "episode_end":
      tl.episodeEnd = e;
      toast(`Episode ${e.episode} ended: ${e.reached_goal ? "reached the ball" : "step limit"} in ${e.steps} steps, MTI ${pct(e.mti)}`, "info", 3000);
      break;
    case "evaluation": tl.evaluation = e; break;
  }
  renderStats();
}
function applyStatus(st) {
  tl.status = st || {};
  if (st && st.episode_id && (!tl.current.episode_id || tl.current.episode_id !== st.episode_id)) {
    tl.current = { run_id: st.run_id, episode_id: st.episode_id, episode: st.episode, step: st.step, who: st.who };
  }
  renderStats();
}
function applySeat(seat) {
  tl.seat = seat;
  const el = $("seat"), b = $("seat-btn");
  if (!seat) return;
  if (tl.role !== "operator") { el.textContent = seat.held ? `Driving: ${seat.holder}` : "Nobody is driving"; b.hidden = true; }
  else if (seat.yours) { el.textContent = "You have control"; b.textContent = "Give control back"; b.hidden = false; }
  else if (seat.held) { el.textContent = `Control is held by ${seat.holder}`; b.hidden = true; }
  else { el.textContent = "Control is free"; b.textContent = "Take control"; b.hidden = false; }
  renderButtons();
}
async function refreshSeat() {
  try { const r = await api("GET", "/api/seat"); if (r.ok) applySeat(r.data); } catch (e) {}
}

// ---- rendering --------------------------------------------------------------
const pct = (x) => (x == null ? "—" : Math.round(100 * x) + " %");
const actName = (i) => (tl.info && tl.info.actions[i] ? tl.info.actions[i].name : String(i));
function renderAll() { renderStats(); renderHealth(); renderPose(); renderButtons(); draw(); }
function renderButtons() {
  const canDrive = tl.role === "operator" && !(tl.seat && tl.seat.held && !tl.seat.yours);
  for (const b of document.querySelectorAll(".drive button, #controls button, #schedule")) b.disabled = !canDrive;
  if (tl.role === "viewer") banner("View only: this link watches the robot but cannot drive it.", "info");
  else if (tl.seat && tl.seat.held && !tl.seat.yours && tl.connected) banner(`${tl.seat.holder} is driving. You can watch until they give control back.`, "info");
  else if (tl.connected) banner("");
}
function renderStats() {
  const cur = tl.current || {}, st = tl.status || {};
  $("s-episode").textContent = cur.episode != null ? cur.episode : (st.episode != null ? st.episode : "—");
  $("s-step").textContent = cur.step != null ? cur.step + (tl.info ? ` / ${tl.info.max_steps}` : "") : "—";
  const walking = tl.state && tl.state.walking;
  $("s-turn").textContent = walking ? "walking…" : (st.paused ? "paused" : (cur.who || (cur.episode_id ? "…" : "no episode")));
  const ls = tl.lastStep;
  $("s-decided").textContent = ls ? ls.decided_by : (st.last_decided_by || "—");
  $("s-decided").title = ls ? `${ls.decided_by}: ${actName(ls.action)}` : "";
  $("s-mti").textContent = ls ? pct(ls.mti) : (st.mti != null ? pct(st.mti) : "—");
  const share = tl.episode ? tl.episode.agent_share : st.agent_share;
  $("s-share").textContent = pct(share);
  const ev = tl.evaluation || st.last_evaluation;
  $("s-eval").textContent = ev ? `after episode ${ev.episode}: success ${pct(ev.success_rate)}, avg cost ${Number(ev.avg_cost).toFixed(2)}` +
    (ev.weights_version != null ? ` (weights v${ev.weights_version})` : "") : "none yet";
  const wv = tl.weights ? tl.weights.version : st.weights_version;
  $("s-weights").textContent = wv != null ? "v" + wv : "—";
  const ee = tl.episodeEnd;
  $("s-last").textContent = ee ? `#${ee.episode}: ${ee.steps} steps, ${ee.reached_goal ? "goal" : "limit"}, MTI ${pct(ee.mti)}` : "—";
  const pr = $("proposal");
  if (tl.proposal) { pr.hidden = false; pr.textContent = `agent proposes: ${actName(tl.proposal.action)} — press to override`; }
  else pr.hidden = true;
}
function renderHealth() {
  const h = $("health");
  h.innerHTML = "";
  for (const name of ["sim", "arbiter", "learner", "gateway"]) {
    const s = tl.health[name];
    const up = !!(s && s.up);
    const chip = document.createElement("span");
    chip.className = "chip " + (up ? "up" : "down");
    chip.dataset.service = name;
    chip.textContent = name + (up ? "" : " down");
    h.appendChild(chip);
  }
}
function renderPose() {
  const st = tl.state;
  if (!st) { $("pose").textContent = "no state yet"; return; }
  const p = st.pose;
  $("pose").textContent = `x ${p[0].toFixed(2)} y ${p[1].toFixed(2)} θ ${(p[2] * 180 / Math.PI).toFixed(0)}°  ` +
    `ball ${st.distance.toFixed(2)} m ${(st.angle * 180 / Math.PI).toFixed(0)}°` + (st.physics ? "" : "  (kinematic)") +
    (st.fallen ? "  FALLEN" : "");
}

const canvas = $("map"), ctx = canvas.getContext("2d");
function fitCanvas() {
  const dpr = window.devicePixelRatio || 1, w = canvas.clientWidth || 300;
  const px = Math.round(w * dpr);
  if (canvas.width !== px) { canvas.width = px; canvas.height = px; }
  draw();
}
window.addEventListener("resize", fitCanvas);
function draw() {
  const W = canvas.width, H = canvas.height, st = tl.state;
  ctx.fillStyle = "#101a23"; ctx.fillRect(0, 0, W, H);
  if (!st) { ctx.fillStyle = "#8ea0b2"; ctx.font = `${W / 22}px system-ui`; ctx.fillText("waiting for the robot…", W * 0.28, H / 2); return; }
  const goal = tl.info ? tl.info.goal_distance_m : 0.5;
  const pts = tl.trail.concat([[st.pose[0], st.pose[1]], [st.ball[0] - goal, st.ball[1] - goal], [st.ball[0] + goal, st.ball[1] + goal]]);
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const [x, y] of pts) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  const span = Math.max(x1 - x0, y1 - y0, 3) + 1.2, cx = (x0 + x1) / 2, cy = (y0 + y1) / 2, k = W / span;
  const X = (x) => W / 2 + (x - cx) * k, Y = (y) => H / 2 - (y - cy) * k;
  // 1 m grid
  ctx.strokeStyle = "#1c2935"; ctx.lineWidth = 1;
  for (let g = Math.floor(cx - span / 2); g <= cx + span / 2; g++) { ctx.beginPath(); ctx.moveTo(X(g), 0); ctx.lineTo(X(g), H); ctx.stroke(); }
  for (let g = Math.floor(cy - span / 2); g <= cy + span / 2; g++) { ctx.beginPath(); ctx.moveTo(0, Y(g)); ctx.lineTo(W, Y(g)); ctx.stroke(); }
  // goal region: within goal_distance of the ball (and facing it within goal_angle)
  ctx.beginPath(); ctx.arc(X(st.ball[0]), Y(st.ball[1]), goal * k, 0, 2 * Math.PI);
  ctx.fillStyle = "rgba(63,185,80,.16)"; ctx.fill(); ctx.setLineDash([6, 5]); ctx.strokeStyle = "#3fb950"; ctx.lineWidth = 2; ctx.stroke(); ctx.setLineDash([]);
  // trail
  if (tl.trail.length > 1) {
    ctx.beginPath(); ctx.moveTo(X(tl.trail[0][0]), Y(tl.trail[0][1]));
    for (const [x, y] of tl.trail) ctx.lineTo(X(x), Y(y));
    ctx.strokeStyle = "rgba(88,166,255,.75)"; ctx.lineWidth = Math.max(2, W / 250); ctx.stroke();
  }
  // ball
  ctx.beginPath(); ctx.arc(X(st.ball[0]), Y(st.ball[1]), Math.max(6, 0.07 * k), 0, 2 * Math.PI); ctx.fillStyle = "#f0883e"; ctx.fill();
  // robot: body and heading
  const rx = X(st.pose[0]), ry = Y(st.pose[1]), th = st.pose[2], r = Math.max(9, 0.15 * k);
  ctx.save(); ctx.translate(rx, ry); ctx.rotate(-th);
  ctx.beginPath(); ctx.moveTo(r * 1.6, 0); ctx.lineTo(-r, r); ctx.lineTo(-r * 0.5, 0); ctx.lineTo(-r, -r); ctx.closePath();
  ctx.fillStyle = st.fallen ? "#f85149" : (st.walking ? "#d2b8ff" : "#e6edf3"); ctx.fill();
  ctx.strokeStyle = "#58a6ff"; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(0, 0); ctx.lineTo(r * 3, 0); ctx.stroke();
  ctx.restore();
  tl.robotPx = [rx / W, ry / H];
  canvas.dataset.robot = `${(rx / W).toFixed(4)},${(ry / H).toFixed(4)}`;
}

// ---- start ------------------------------------------------------------------
async function init() {
  if (!token) {
    setConn("lost", "no token");
    banner("This page needs a token: open the operator or viewer URL printed by `make up`.");
    renderButtons(); draw(); return;
  }
  for (;;) {
    try {
      const r = await api("GET", "/api/info");
      if (r.status === 401) { setConn("lost", "bad token"); banner("This link's token is not valid for this gateway."); return; }
      if (r.ok) { tl.info = r.data; tl.role = r.data.role; break; }
    } catch (e) { setConn("lost", "gateway unreachable"); banner("The gateway does not answer — retrying…"); }
    await new Promise((res) => setTimeout(res, 1000));
  }
  $("role").textContent = tl.role === "operator" ? "operator" : "viewer";
  renderAll();
  fitCanvas();
  connect();
  loadSchedule();
}
init();
