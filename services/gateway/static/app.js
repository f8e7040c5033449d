// teleolearn teaching page: plain JS, no build step.
// REST for commands (the reply says accepted or why not), one WebSocket for
// everything that happens (resumes after a drop without a reload).
"use strict";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
// The gateway trades the URL's ?token= for an HttpOnly session cookie and redirects here without it;
// a token in the URL is still honoured (a page served from elsewhere), never stored.
const token = params.get("token") || "";
const robot = params.get("robot");  // a fleet's robot (?robot=r2); none: the gateway's first
const withRobot = (path) => robot ? path + (path.includes("?") ? "&" : "?") + "robot=" + encodeURIComponent(robot) : path;
const clientId = sessionStorage.getItem("tl-client") ||
  (crypto.randomUUID ? crypto.randomUUID() : String(Math.random()).slice(2)).slice(0, 12);
sessionStorage.setItem("tl-client", clientId);
const myName = params.get("name") || localStorage.getItem("tl-name") || ("operator-" + clientId.slice(0, 4));

const tl = window.tl = {
  info: null, role: null, state: null, current: {}, lastStep: null, proposal: null, episode: null,
  episodeEnd: null, evaluation: null, weights: null, status: {}, health: {}, seat: null, trail: [],
  boot: null, seq: 0, ws: null, connected: false, reconnects: 0, frames: 0, lastError: "", robotPx: null,
  pending: false, lastFrameAt: 0,
  walking: null,        // {episode_id, step, by, action}: a decision was accepted, the robot walks it out
  policy: null, curves: { episodes: [], evaluations: [] }, runs: [],
  view: { on: false, frames: { follow: 0, head: 0 }, fps: { follow: 0, head: 0 } },
  taps: 0, accepted: 0, refused: 0,  // commands this page sent, and how the arbiter answered
  commandMs: [],        // the round trips (ms) of the last 10 commands: how early the override window closes
  refusals: [],         // the last commands the arbiter refused: {code, phase} (the phase the page was in at the tap)
  walks: [],            // {step, by, accepted, done, duration}: wall time of each walk against its sim time
  log: [],              // what the page showed, for tests: [t, phase, step, canDrive]
};

// ---- REST -----------------------------------------------------------------
function headers() {
  const h = { "X-Client-Id": clientId, "X-Operator": myName, "Content-Type": "application/json" };
  if (token) h["Authorization"] = "Bearer " + token;
  return h;
}
async function api(method, path, body) {
  const r = await fetch(withRobot(path), { method, headers: headers(), body: body === undefined ? undefined : JSON.stringify(body) });
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  return { status: r.status, ok: r.ok, data };
}
const detail = (r) => (r.data && r.data.detail) || String(r.status);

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

// ---- whose turn: one answer, from events -------------------------------------
// The phase comes from the stream's events (turn, proposal, accepted, step, status), never from polling:
// "operator" and "proposal" (inside the override window) are the only phases in which a tap is accepted.
function proposalLeft() {
  const p = tl.proposal, cur = tl.current;
  if (!p || p.episode_id !== cur.episode_id || p.step !== cur.step) return 0;
  return Math.max(0, p.deadline_s * 1000 - windowMargin(p.deadline_s * 1000) - (performance.now() - p._at));
}
// The page closes the override window this much before the arbiter does: a tap at the very end would
// otherwise reach the arbiter after its window (the proposal's trip here plus the command's trip there).
// At least WINDOW_MARGIN_MS; on a slow link (or a loaded machine) 1.5 times the median of the page's last
// 10 commands' round trips, commands not yet made counting as quick: a tap the arbiter would refuse is not
// offered. Not the slowest, and not the median of the first few: one 0.5 s hiccup then closed half of a
// 1.5 s window for the next ten taps (beside a second make test). And never more than half the window: a
// margin that closed it all would never see another command to learn that the link is quick again. A tap
// that does reach the arbiter late is refused there, the page says so, and its round trip counts.
const WINDOW_MARGIN_MS = 150, ROUND_TRIPS_KEPT = 10;
function windowMargin(deadline_ms) {
  const ms = tl.commandMs.concat(Array(ROUND_TRIPS_KEPT - tl.commandMs.length).fill(0)).sort((a, b) => a - b);
  return Math.min(deadline_ms / 2, Math.max(WINDOW_MARGIN_MS, 1.5 * ms[ROUND_TRIPS_KEPT / 2]));
}
function phase() {
  const cur = tl.current || {};
  if (!cur.episode_id) return "none";
  const w = tl.walking;
  if (w && w.episode_id === cur.episode_id && w.step === cur.step) return "walking";
  if (tl.status.paused) return "paused";
  if (proposalLeft() > 0) return "proposal";
  if (cur.who === "operator") return "operator";
  if (cur.who === "agent") return "agent";
  return "wait";
}
function seatBlocks() { return !!(tl.seat && tl.seat.held && !tl.seat.yours); }
function canDrive() {
  const ph = phase();
  return tl.role === "operator" && tl.connected && !seatBlocks() && !tl.pending && (ph === "operator" || ph === "proposal");
}
function startWalking(episode_id, step, by, action) {
  if (tl.current.episode_id === episode_id && tl.current.step === step) {
    if (!(tl.walking && tl.walking.step === step && tl.walking.episode_id === episode_id)) {
      tl.walks.push({ episode_id, step, by, accepted: performance.now(), done: null, duration: null });
      if (tl.walks.length > 1000) tl.walks.splice(0, 100);
    }
    tl.walking = { episode_id, step, by, action };
    tl.proposal = null;
    renderTurn();
  }
}

// ---- driving --------------------------------------------------------------
async function send(name, btn, tapAt) {
  const cur = tl.current || {};
  const body = { step: cur.step == null ? 0 : cur.step, action: name };
  const tappedIn = phase();
  if (cur.episode_id) body.episode_id = cur.episode_id;
  tl.pending = true;
  renderTurn();
  if (btn) btn.classList.add("sent");
  tl.taps += 1;
  const sentAt = performance.now();
  try {
    const r = await api("POST", "/api/command", body);
    tl.commandMs.push(performance.now() - sentAt);
    if (tl.commandMs.length > ROUND_TRIPS_KEPT) tl.commandMs.shift();
    if (r.ok) tl.accepted += 1; else if (r.status === 409 || r.status === 423) tl.refused += 1;
    if (r.ok) {
      startWalking(r.data.episode_id, r.data.step, r.data.decided_by, r.data.action);
      const w = tl.walks.find((x) => x.episode_id === r.data.episode_id && x.step === r.data.step);
      if (w && tapAt != null) { w.tapAt = tapAt; w.replyBy = r.data.decided_by; }
      toast(`${name} — step ${r.data.step}` + (r.data.decided_by === "override" ? " (you overrode the agent)" : ""), "ok", 1200);
    } else if (r.status === 409) {
      tl.refusals.push({ code: r.data && r.data.code, phase: tappedIn });
      if (tl.refusals.length > 100) tl.refusals.shift();
      toast("Refused: " + detail(r), "error");
    } else if (r.status === 423) {
      toast(`Control is held by ${r.data.holder}.`, "error");
      refreshSeat();
    } else {
      toast(`Not accepted (${r.status}): ` + detail(r), "error");
    }
  } catch (e) {
    toast("Not sent: the connection to the gateway is down.", "error");
  } finally {
    tl.pending = false;
    if (btn) setTimeout(() => btn.classList.remove("sent"), 150);
    renderTurn();
  }
}
tl.send = send;  // tests send a command the page would not offer, to see the arbiter's refusal shown
function drive(name, btn) {
  if (!tl.info) return;
  if (tl.role !== "operator") { toast("This link is view only: it cannot drive.", "error"); return; }
  const tapAt = performance.now();
  if (!canDrive()) {
    const ph = phase();
    if (seatBlocks()) toast(`Control is held by ${tl.seat.holder}.`, "error");
    else if (ph === "walking") toast("Wait: the robot is still walking.", "info", 1200);
    else if (ph === "paused") toast("Paused: press Resume first.", "info", 1500);
    return;
  }
  send(name, btn, tapAt);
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
      else toast(`${b.dataset.op} refused: ` + detail(r), "error");
    } catch (e) { toast("Not sent: the connection to the gateway is down.", "error"); }
  });
}
// Stop: says so at once, then what the arbiter answered (it pauses and halts the robot as soon as safe).
$("stop-btn").addEventListener("click", async () => {
  const t0 = performance.now();
  toast("Stopping…", "info", 3000);
  try {
    const r = await api("POST", "/api/stop");
    tl.stopAckMs = performance.now() - t0;
    if (r.ok) { applyStatus(r.data.status); toast("Stopped: the robot halts as soon as it is safe. Resume to go on.", "ok", 4000); }
    else toast("Stop refused: " + detail(r), "error");
  } catch (e) { toast("Not sent: the connection to the gateway is down.", "error"); }
});
$("newrun-btn").addEventListener("click", () => { $("newrun-ask").hidden = false; $("newrun-btn").hidden = true; });
$("newrun-no").addEventListener("click", () => { $("newrun-ask").hidden = true; $("newrun-btn").hidden = false; });
$("newrun-yes").addEventListener("click", async () => {
  $("newrun-ask").hidden = true; $("newrun-btn").hidden = false;
  const r = await api("POST", "/api/runs");
  if (r.ok) {
    applyStatus(r.data.status);
    tl.curves = { episodes: [], evaluations: [] }; drawCurves(); loadRuns();
    toast(`New run ${String(r.data.status.run_id || "").slice(0, 8)} started; the old one is kept.`, "ok", 4000);
  } else toast("New run refused: " + detail(r), "error");
});
$("schedule").addEventListener("change", async (e) => {
  const before = shareNow(), changes = (tl.changes || []).length;
  const r = await api("PUT", "/api/schedule", { mode: e.target.value });
  if (!r.ok) { toast("schedule refused: " + detail(r), "error"); loadSchedule(); return; }
  await new Promise((res) => setTimeout(res, 300));
  if ((tl.changes || []).length > changes) return;  // the arbiter's status event said what changed
  const st = (await api("GET", "/api/state")).data || {};
  if (st.status) applyStatus(st.status);
  const after = shareNow();
  // Say what happened to the episode under way, not only what was asked.
  const now = after !== before ? `this episode's agent share is now ${pct(after)}`
    : `this episode keeps agent share ${pct(after)}; it applies from the next episode`;
  toast(`Schedule ${r.data.mode}: ${now}.`, "ok", 5000);
});
// The seat: the first move takes a free seat; taking it from another operator asks first.
$("seat-btn").addEventListener("click", async () => {
  if (tl.seat && tl.seat.yours) {
    const r = await api("DELETE", "/api/seat");
    if (r.ok) applySeat(r.data);
  } else if (tl.seat && tl.seat.held) {  // someone else has it: ask before taking it from them
    $("takeover-q").textContent = `Take control from ${tl.seat.holder}?`;
    $("takeover").hidden = false;
    $("seat-btn").hidden = true;
  }
});
$("takeover-yes").addEventListener("click", async () => {
  $("takeover").hidden = true;
  const r = await api("POST", "/api/seat", { name: myName, take_over: true });
  if (r.ok) { applySeat(r.data); toast("You have control.", "ok", 1500); }
  else toast("Could not take control: " + detail(r), "error");
});
$("takeover-no").addEventListener("click", () => { $("takeover").hidden = true; applySeat(tl.seat); });
window.addEventListener("pagehide", () => {
  if (tl.seat && tl.seat.yours) {
    fetch(withRobot("/api/seat"), { method: "DELETE", headers: headers(), keepalive: true }).catch(() => {});
  }
});
// While this page holds the seat it renews it (the gateway's deadman token lives as long as the page is here).
// A renewal never takes a free seat: one in flight while the person gives control back must not take it back.
setInterval(() => { if (tl.seat && tl.seat.yours && tl.connected) api("POST", "/api/seat", { name: myName, renew: true }).catch(() => {}); }, 20000);
async function loadSchedule() {
  try { const r = await api("GET", "/api/schedule"); if (r.ok) $("schedule").value = r.data.mode; } catch (e) {}
}

// ---- stream ---------------------------------------------------------------
let backoff = 250, pingTimer = null;
function connect() {
  const proto = location.protocol === "https:" ? "wss" : "ws";
  const q = new URLSearchParams(token ? { token, client_id: clientId } : { client_id: clientId });
  if (robot) q.set("robot", robot);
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
    renderTurn();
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
    case "weights": tl.weights = f.data; renderStats(); policyMaybe(); break;
    case "status": applyStatus(f.data); break;
    case "seat": refreshSeat(); break;
    case "pong": break;
  }
}
// A stream that goes silent (a half-open connection on a phone) is closed and reopened.
setInterval(() => {
  if (tl.ws && tl.connected && Date.now() - tl.lastFrameAt > 25000) { try { tl.ws.close(); } catch (e) {} }
}, 5000);

function applySnapshot(s) {
  if (s.state) tl.state = s.state;  // a restarted gateway may not have seen the robot yet
  tl.current = s.current || {}; tl.episode = s.episode; tl.lastStep = s.last_step;
  tl.proposal = s.proposal ? Object.assign({}, s.proposal, { _at: performance.now() - 1e9 }) : null;  // age unknown: closed
  tl.episodeEnd = s.episode_end; tl.evaluation = s.evaluation; tl.weights = s.weights;
  tl.status = s.status || {}; tl.health = s.health || {};
  tl.walking = tl.status.walking && tl.current.episode_id ?
    { episode_id: tl.current.episode_id, step: tl.current.step, by: tl.status.last_decided_by } : null;
  if ((s.trail || []).length || !tl.trail.length) tl.trail = (s.trail || []).slice();
  applySeat(s.seat);
  renderAll();
  policyMaybe();
}
function applyState(st) {
  tl.state = st;
  const p = st.pose, last = tl.trail[tl.trail.length - 1];
  if (!last || Math.hypot(p[0] - last[0], p[1] - last[1]) > 0.005) tl.trail.push([p[0], p[1]]);
  if (tl.trail.length > 4000) tl.trail.splice(0, tl.trail.length - 4000);
  draw(); renderPose(); drawPolicy();
}
function applyEvent(e) {
  switch (e.type) {
    case "episode_start":
      tl.episode = e; tl.trail = [[e.state.pose[0], e.state.pose[1]]]; tl.lastStep = null; tl.proposal = null;
      tl.walking = null;
      tl.current = { run_id: e.run_id, episode_id: e.episode_id, episode: e.episode, step: 0, who: null };
      applyState(e.state);
      viewStill();
      break;
    case "turn":
      tl.current = { run_id: e.run_id, episode_id: e.episode_id, episode: e.episode, step: e.step, who: e.who };
      tl.proposal = null;
      if (tl.walking && !(tl.walking.episode_id === e.episode_id && tl.walking.step === e.step)) tl.walking = null;
      break;
    case "proposal":
      tl.proposal = Object.assign({}, e, { _at: performance.now() });
      countdown();
      break;
    case "accepted":  // a decision was committed (operator, override or agent): the robot walks it out
      startWalking(e.episode_id, e.step, e.decided_by, e.action);
      break;
    case "step": {
      const walk = tl.walks.find((w) => w.episode_id === e.episode_id && w.step === e.step && w.done == null);
      if (walk) { walk.done = performance.now(); walk.duration = e.state.duration; renderWalk(walk); }
      tl.lastStep = e; tl.proposal = null;
      if (tl.current.episode_id === e.episode_id && tl.current.step <= e.step) {
        tl.current = Object.assign({}, tl.current, { step: e.step + 1, who: null });
      }
      tl.walking = null;
      applyState(e.state);
      viewStill();
      break;
    }
    case "episode_end":
      tl.episodeEnd = e;
      tl.walking = null;
      toast(`Episode ${e.episode} ended: ${e.reached_goal ? "reached the ball" : "step limit"} in ${e.steps} steps, MTI ${pct(e.mti)}`, "info", 3000);
      curvesAdd("episodes", e);
      break;
    case "evaluation": tl.evaluation = e; curvesAdd("evaluations", e); break;
    case "status":
      applyStatus(e.status || e);
      if (e.change) { tl.changes = (tl.changes || []).concat([e.change]); toast(e.change, "info", 4000); }
      return;
  }
  renderStats();
}
function applyStatus(st) {
  const before = tl.status || {};
  tl.status = st || {};
  if (st && st.episode_id && (!tl.current.episode_id || tl.current.episode_id !== st.episode_id)) {
    tl.current = { run_id: st.run_id, episode_id: st.episode_id, episode: st.episode, step: st.step, who: st.who };
  }
  if (st && st.run_id && st.run_id !== before.run_id) loadRuns();
  if (st && st.weights_version !== before.weights_version) policyMaybe();
  renderStats();
}
function applySeat(seat) {
  const was = tl.seat;
  tl.seat = seat;
  const el = $("seat"), b = $("seat-btn");
  if (!seat) return;
  $("takeover").hidden = true;
  if (tl.role !== "operator") { el.textContent = seat.held ? `Driving: ${seat.holder}` : "Nobody is driving"; b.hidden = true; }
  else if (seat.yours) { el.textContent = "You have control"; b.textContent = "Give control back"; b.hidden = false; }
  else if (seat.held) {
    el.textContent = `${seat.holder} has control`; b.textContent = "Take over…"; b.hidden = false;
    if (was && was.yours) toast(`${seat.holder} took control.`, "info", 4000);
  } else { el.textContent = "Control is free: your first move takes it"; b.hidden = true; }
  renderButtons();
}
async function refreshSeat() {
  try { const r = await api("GET", "/api/seat"); if (r.ok) applySeat(r.data); } catch (e) {}
}

// ---- rendering --------------------------------------------------------------
const pct = (x) => (x == null ? "—" : Math.round(100 * x) + " %");
const actName = (i) => (tl.info && tl.info.actions[i] ? tl.info.actions[i].name : String(i));
const deg = (rad) => Math.round(rad * 180 / Math.PI);
function shareNow() { return tl.status.agent_share != null ? tl.status.agent_share : (tl.episode ? tl.episode.agent_share : null); }
function renderAll() { renderStats(); renderHealth(); renderPose(); renderButtons(); draw(); }
function renderButtons() {
  const ok = canDrive();
  for (const b of document.querySelectorAll(".drive button")) b.disabled = !ok;
  const control = tl.role === "operator" && !seatBlocks();
  for (const b of document.querySelectorAll("#controls button, #schedule, #runs button")) b.disabled = !control;
  const p = tl.proposal, ph = phase();
  for (const b of document.querySelectorAll(".drive button")) {
    b.classList.toggle("proposed", ph === "proposal" && p && actName(p.action) === b.dataset.action);
  }
  $("drive").hidden = tl.role === "viewer";
  if (tl.role === "viewer") banner("View only: this link watches the robot but cannot drive it.", "info");
  else if (seatBlocks() && tl.connected) banner(`${tl.seat.holder} is driving. You can watch, or take over (below).`, "info");
  else if (tl.connected) banner(tl.status.hold && tl.status.hold !== "paused" ? "The agent waits: " + tl.status.hold : "");
}
function renderTurn() {
  const ph = phase(), cur = tl.current || {}, card = $("turn");
  card.dataset.phase = ph;
  const w = tl.walking, p = tl.proposal;
  let who;
  if (ph === "walking") who = "walking… " + (w && w.action != null ? actName(w.action) : "") + (w && w.by ? ` (${w.by})` : "");
  else if (ph === "paused") who = "paused";
  else if (ph === "proposal") who = "agent's move — you may override";
  else if (ph === "operator") who = tl.role === "operator" && !seatBlocks() ? "your move" : "operator's move";
  else if (ph === "agent") who = "agent's move";
  else if (ph === "none") who = "no episode";
  else who = tl.status.hold ? "waiting: " + tl.status.hold : "…";
  $("s-turn").textContent = who;
  $("turn-step").textContent = cur.step != null ? `step ${cur.step}` + (tl.info ? ` / ${tl.info.max_steps}` : "") : "";
  const box = $("proposal");
  if (ph === "proposal") {
    box.hidden = false;
    $("proposal-text").textContent = `Agent proposes ${actName(p.action)}: tap a move within`;
  } else box.hidden = true;
  renderQ(ph === "proposal" || (ph === "walking" && w && w.by === "agent") ? p || tl.lastProposal : null);
  renderBall();
  renderButtons();
  const entry = [Math.round(performance.now()), ph, cur.step, canDrive()];
  const last = tl.log[tl.log.length - 1];
  if (!last || last[1] !== entry[1] || last[2] !== entry[2] || last[3] !== entry[3]) {
    tl.log.push(entry);
    if (tl.log.length > 5000) tl.log.splice(0, 1000);
  }
}
function renderQ(p) {
  const el = $("qvals");
  if (!p || !p.q) { el.hidden = true; return; }
  tl.lastProposal = p;
  const conf = p.confidence ? (Array.isArray(p.confidence[0]) ? p.confidence[0] : p.confidence) : null;
  const best = p.q.indexOf(Math.min(...p.q));
  el.innerHTML = "";
  p.q.forEach((q, i) => {
    const d = document.createElement("div");
    if (i === best) d.className = "best";
    d.title = "Q: expected cost to reach the goal (lower is better)" + (conf ? "; confidence in [0, 1]" : "");
    d.innerHTML = `${actName(i)} <b>Q ${q.toFixed(2)}</b>` + (conf && conf[i] != null ? `<small>conf ${Math.round(100 * conf[i])} %</small>` : "");
    el.appendChild(d);
  });
  el.hidden = false;
}
// The override window's countdown (the proposal disappears when it runs out).
let countdownRaf = 0;
function countdown() {
  cancelAnimationFrame(countdownRaf);
  const tick = () => {
    const left = proposalLeft(), p = tl.proposal;
    if (p && left > 0) {
      $("countdown-s").textContent = (left / 1000).toFixed(1) + " s";
      $("countdown").style.transform = `scaleX(${left / Math.max(1, p.deadline_s * 1000 - windowMargin(p.deadline_s * 1000))})`;
      if ($("turn").dataset.phase !== "proposal") renderTurn();
      countdownRaf = requestAnimationFrame(tick);
    } else {
      if (p && tl.current.episode_id === p.episode_id && tl.current.step === p.step && p.deadline_s > 0) {
        startWalking(p.episode_id, p.step, "agent", p.action);  // the window closed: the agent's move goes ahead
      }
      renderTurn();
    }
  };
  tick();
}
function renderBall() {
  const st = tl.state, el = $("ball");
  if (!st) { el.textContent = "Ball —"; return; }
  const a = deg(st.angle);
  const side = Math.abs(a) < 3 ? "straight ahead" : (a > 0 ? `${a}° to the left` : `${-a}° to the right`);
  const goal = tl.info && st.distance <= tl.info.goal_distance_m && Math.abs(a) < tl.info.goal_angle_deg;
  el.innerHTML = `Ball <b>${st.distance.toFixed(2)} m</b> ${side}` + (goal ? " — at the goal" : "") + (st.getting_up ? " — getting up" : st.fallen ? " — FALLEN" : "");
}
function renderStats() {
  const cur = tl.current || {}, st = tl.status || {};
  $("s-episode").textContent = cur.episode != null ? cur.episode : (st.episode != null ? st.episode : "—");
  $("s-step").textContent = cur.step != null ? cur.step + (tl.info ? ` / ${tl.info.max_steps}` : "") : "—";
  const ls = tl.lastStep;
  $("s-decided").textContent = ls ? ls.decided_by : (st.last_decided_by || "—");
  $("s-decided").title = ls ? `${ls.decided_by}: ${actName(ls.action)}` : "";
  $("s-mti").textContent = ls ? pct(ls.mti) : (st.mti != null ? pct(st.mti) : "—");
  $("s-share").textContent = pct(shareNow());
  const ev = tl.evaluation || st.last_evaluation;
  $("s-eval").textContent = ev ? `after episode ${ev.episode}: success ${pct(ev.success_rate)}, avg cost ${Number(ev.avg_cost).toFixed(2)}` +
    (ev.weights_version != null ? ` (weights v${ev.weights_version})` : "") : "none yet";
  const wv = tl.weights ? tl.weights.version : st.weights_version;
  $("s-weights").textContent = wv != null ? "v" + wv : "—";
  const ee = tl.episodeEnd;
  $("s-last").textContent = ee ? `#${ee.episode}: ${ee.steps} steps, ${ee.reached_goal ? "goal" : "limit"}, MTI ${pct(ee.mti)}` : "—";
  renderTurn();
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
  $("pose").textContent = `x ${p[0].toFixed(2)} y ${p[1].toFixed(2)} heading ${deg(p[2])}°` + (st.physics ? "" : "  (kinematic model, not physics)");
  renderBall();
}

// ---- the top-down map ----------------------------------------------------------
function fitCanvas(canvas) {
  const dpr = window.devicePixelRatio || 1, w = canvas.clientWidth || 300, h = canvas.clientHeight || w;
  const pw = Math.round(w * dpr), ph = Math.round(h * dpr);
  if (canvas.width !== pw || canvas.height !== ph) { canvas.width = pw; canvas.height = ph; }
}
const canvas = $("map"), ctx = canvas.getContext("2d");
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
  ctx.strokeStyle = "#1c2935"; ctx.lineWidth = 1;  // 1 m grid
  for (let g = Math.floor(cx - span / 2); g <= cx + span / 2; g++) { ctx.beginPath(); ctx.moveTo(X(g), 0); ctx.lineTo(X(g), H); ctx.stroke(); }
  for (let g = Math.floor(cy - span / 2); g <= cy + span / 2; g++) { ctx.beginPath(); ctx.moveTo(0, Y(g)); ctx.lineTo(W, Y(g)); ctx.stroke(); }
  ctx.beginPath(); ctx.arc(X(st.ball[0]), Y(st.ball[1]), goal * k, 0, 2 * Math.PI);  // goal region
  ctx.fillStyle = "rgba(63,185,80,.16)"; ctx.fill(); ctx.setLineDash([6, 5]); ctx.strokeStyle = "#3fb950"; ctx.lineWidth = 2; ctx.stroke(); ctx.setLineDash([]);
  if (tl.trail.length > 1) {
    ctx.beginPath(); ctx.moveTo(X(tl.trail[0][0]), Y(tl.trail[0][1]));
    for (const [x, y] of tl.trail) ctx.lineTo(X(x), Y(y));
    ctx.strokeStyle = "rgba(88,166,255,.75)"; ctx.lineWidth = Math.max(2, W / 250); ctx.stroke();
  }
  ctx.beginPath(); ctx.arc(X(st.ball[0]), Y(st.ball[1]), Math.max(6, 0.07 * k), 0, 2 * Math.PI); ctx.fillStyle = "#f0883e"; ctx.fill();
  const rx = X(st.pose[0]), ry = Y(st.pose[1]), th = st.pose[2], r = Math.max(9, 0.15 * k);
  const p = phase() === "proposal" ? tl.proposal : null;
  if (p && tl.info && tl.info.actions[p.action]) {  // where the agent's proposal would take the robot
    const m = tl.info.actions[p.action].move, c = Math.cos(th), s = Math.sin(th);
    const px = st.pose[0] + c * m[0] - s * m[1], py = st.pose[1] + s * m[0] + c * m[1];
    ctx.setLineDash([5, 4]); ctx.strokeStyle = "#d2b8ff"; ctx.lineWidth = 3;
    ctx.beginPath(); ctx.moveTo(rx, ry); ctx.lineTo(X(px), Y(py)); ctx.stroke(); ctx.setLineDash([]);
  }
  ctx.save(); ctx.translate(rx, ry); ctx.rotate(-th);  // the robot: an arrowhead pointing where it faces
  ctx.beginPath(); ctx.moveTo(r * 1.6, 0); ctx.lineTo(-r, r); ctx.lineTo(-r * 0.5, 0); ctx.lineTo(-r, -r); ctx.closePath();
  ctx.fillStyle = st.fallen ? "#f85149" : (st.walking ? "#d2b8ff" : "#e6edf3"); ctx.fill();
  ctx.restore();
  tl.robotPx = [rx / W, ry / H];
  canvas.dataset.robot = `${(rx / W).toFixed(4)},${(ry / H).toFixed(4)}`;
}

// ---- what the agent thinks: the policy map ---------------------------------------
const pcanvas = $("policy"), pctx = pcanvas.getContext("2d");
const ACTION_RGB = [[63, 185, 80], [88, 166, 255], [210, 168, 255]];
let policyBusy = false, policyWanted = false;
function policyVersion() { return tl.weights ? tl.weights.version : tl.status.weights_version; }
async function policyMaybe() {
  // Redrawn once per weights version (and when a learner without weights says it has a new one).
  const v = policyVersion();
  if (!tl.info || (tl.policy && tl.policy.version === v && v != null)) return;
  if (policyBusy) { policyWanted = true; return; }
  policyBusy = true;
  try {
    const r = await api("GET", "/api/policy?n_distance=20&n_angle=36");
    if (r.ok) { tl.policy = r.data; $("policy-version").textContent = `(weights v${r.data.version})`; drawPolicy(); }
    else { tl.policyError = detail(r); drawPolicy(); }
  } catch (e) { /* the connection is down: the next version retries */ }
  policyBusy = false;
  if (policyWanted) { policyWanted = false; setTimeout(policyMaybe, 500); }
}
function drawPolicy() {
  const W = pcanvas.width, H = pcanvas.height, m = tl.policy, g = pctx;
  g.fillStyle = "#101a23"; g.fillRect(0, 0, W, H);
  const L = W * 0.1, B = H * 0.12, pw = W - L - W * 0.02, ph = H - B - H * 0.03;
  g.font = `${Math.max(10, W / 40)}px system-ui`; g.fillStyle = "#8ea0b2";
  if (!m) {
    const e = tl.policyError || "";
    g.fillText(e.includes("no policy yet") ? "no policy yet: the agent learns after the first episode"
      : (e ? "no policy: " + e.slice(0, 60) : "waiting for the agent's policy…"), W * 0.04, H / 2);
    return;
  }
  const nd = m.distances_m.length, na = m.angles_deg.length, dmax = tl.info.distance_scale_m;
  let vmin = Infinity, vmax = -Infinity;
  for (const row of m.value) for (const v of row) { vmin = Math.min(vmin, v); vmax = Math.max(vmax, v); }
  const span = vmax - vmin || 1;
  const cw = pw / na, ch = ph / nd;
  // x: the angle to the ball, +180 (behind, on the left) .. 0 (ahead) .. -180 (behind, on the right)
  const X = (a) => L + (180 - a) / 360 * pw, Y = (d) => H - B - d / dmax * ph;
  for (let i = 0; i < nd; i++) for (let j = 0; j < na; j++) {
    const c = ACTION_RGB[m.greedy[i][j]] || [128, 128, 128], t = 0.3 + 0.7 * (1 - (m.value[i][j] - vmin) / span);
    g.fillStyle = `rgb(${c[0] * t | 0},${c[1] * t | 0},${c[2] * t | 0})`;
    g.fillRect(X(m.angles_deg[j]) - cw / 2, Y(m.distances_m[i]) - ch / 2, cw + 0.5, ch + 0.5);
  }
  g.setLineDash([4, 3]); g.strokeStyle = "#e6edf3"; g.lineWidth = 1.5;  // the goal region
  g.strokeRect(X(m.goal_angle_deg), Y(m.goal_distance_m), X(-m.goal_angle_deg) - X(m.goal_angle_deg), Y(0) - Y(m.goal_distance_m));
  g.setLineDash([]);
  g.fillStyle = "#8ea0b2";
  for (const a of [180, 90, 0, -90, -180]) g.fillText(a === 0 ? "0°" : (a > 0 ? `${a}° L` : `${-a}° R`), X(a) - (a === -180 ? W * 0.07 : a === 180 ? 0 : W * 0.03), H - B * 0.25);
  for (let d = 0; d <= dmax; d += 1) g.fillText(`${d} m`, 2, Y(d) + 4);
  const st = tl.state;  // the robot now
  if (st) {
    const a = st.angle * 180 / Math.PI, d = Math.min(st.distance, dmax), x = X(a), y = Y(d), r = Math.max(5, W / 60);
    g.strokeStyle = "#000"; g.lineWidth = 4; g.beginPath(); g.arc(x, y, r, 0, 2 * Math.PI); g.stroke();
    g.strokeStyle = "#fff"; g.lineWidth = 2; g.beginPath(); g.arc(x, y, r, 0, 2 * Math.PI); g.stroke();
    pcanvas.dataset.here = `${((x) / W).toFixed(3)},${(y / H).toFixed(3)}`;
  }
  pcanvas.dataset.version = String(m.version);
}

// ---- learning curves (figs. 6-2 and 6-3) -------------------------------------
const ccanvas = $("curves"), cctx = ccanvas.getContext("2d");
async function loadCurves() {
  try {
    const [e, v] = await Promise.all([api("GET", "/api/episodes?limit=100000"), api("GET", "/api/evaluations?limit=100000")]);
    if (e.ok) tl.curves.episodes = e.data.rows.filter((r) => r.ended != null || r.reached_goal != null);
    if (v.ok) tl.curves.evaluations = v.data.rows;
  } catch (err) { /* drawn when it answers */ }
  drawCurves();
}
function curvesAdd(kind, row) {
  if (row.run_id && tl.current.run_id && row.run_id !== tl.current.run_id) return;
  const list = tl.curves[kind].filter((r) => r.episode !== row.episode);
  list.push(row);
  tl.curves[kind] = list;
  drawCurves();
}
function drawCurves() {
  const W = ccanvas.width, H = ccanvas.height, g = cctx;
  g.fillStyle = "#101a23"; g.fillRect(0, 0, W, H);
  const eps = tl.curves.episodes.slice().sort((a, b) => a.episode - b.episode);
  const evs = tl.curves.evaluations.slice().sort((a, b) => a.episode - b.episode);
  const n = Math.max(5, ...eps.map((r) => r.episode), ...evs.map((r) => r.episode));
  const L = W * 0.09, R = W * 0.08, gap = H * 0.1, top = H * 0.05, ph = (H - top - gap * 1.6) / 2, pw = W - L - R;
  const X = (k) => L + (k - 0.5) / n * pw;
  g.font = `${Math.max(10, W / 46)}px system-ui`;
  const panel = (y0, label) => {
    g.strokeStyle = "#243241"; g.lineWidth = 1; g.strokeRect(L, y0, pw, ph);
    g.fillStyle = "#8ea0b2"; g.fillText(label, L + 4, y0 + 12 * (W / 600));
  };
  const line = (pts, color, dashed) => {
    if (!pts.length) return;
    g.strokeStyle = color; g.fillStyle = color; g.lineWidth = 2; g.setLineDash(dashed ? [5, 4] : []);
    g.beginPath(); pts.forEach(([x, y], i) => (i ? g.lineTo(x, y) : g.moveTo(x, y))); g.stroke(); g.setLineDash([]);
    for (const [x, y] of pts) { g.beginPath(); g.arc(x, y, 2.5, 0, 2 * Math.PI); g.fill(); }
  };
  // test cost, 0 .. 5 (the cap: a failed trial)
  const cap = 5, y1 = top, Yc = (v) => y1 + ph - Math.min(v, cap) / cap * ph;
  panel(y1, "test cost (avg of 8 spots)");
  g.fillStyle = "#8ea0b2"; g.fillText("5", L - W * 0.03, Yc(5) + 8); g.fillText("0", L - W * 0.03, Yc(0));
  line(evs.map((r) => [X(r.episode), Yc(r.avg_cost)]), "#58a6ff");
  const solved = evs.find((r) => r.success_rate >= 1);
  if (solved) {  // the thesis's dashed border: from here every test trial succeeded
    g.setLineDash([4, 4]); g.strokeStyle = "#3fb950"; g.beginPath(); g.moveTo(X(solved.episode), y1); g.lineTo(X(solved.episode), y1 + ph); g.stroke(); g.setLineDash([]);
  }
  // MTI 0 .. 100 % (left), MTIA = MTI / (1 - MTI), clipped at 20 (right)
  const y2 = top + ph + gap, Ym = (v) => y2 + ph - v * ph, Ya = (v) => y2 + ph - Math.min(v, 20) / 20 * ph;
  panel(y2, "MTI and MTIA per episode");
  g.fillStyle = "#8ea0b2"; g.fillText("100%", 0, Ym(1) + 8); g.fillText("0", L - W * 0.03, Ym(0));
  g.fillText("20", W - R + 4, Ya(20) + 8);
  const mti = (r) => r.mti != null ? r.mti : (r.steps ? r.agent_steps / r.steps : 0);
  line(eps.map((r) => [X(r.episode), Ym(mti(r))]), "#d2b8ff");
  line(eps.map((r) => { const m = mti(r); return [X(r.episode), Ya(m >= 1 ? 20 : m / (1 - m))]; }), "#d29922", true);
  g.fillStyle = "#8ea0b2";
  const stepK = Math.max(1, Math.ceil(n / 10));
  for (let k = 1; k <= n; k += stepK) g.fillText(String(k), X(k) - 4, H - gap * 0.2);
  ccanvas.dataset.points = `${eps.length},${evs.length}`;
}

// ---- see the robot: the 3D view and the head camera, from the sim's render ----------
const VIEW_SIZE = { follow: [320, 240], head: [160, 120] };
function viewWanted() { return $("view-toggle").checked && !document.hidden; }
async function viewLoop(camera) {
  // One request at a time per camera, each as soon as the last picture arrived (while the robot walks);
  // a still picture after each step otherwise (and always in fast pace, where a walk takes no time).
  const img = $("img-" + camera);
  let last = 0;
  while (viewWanted()) {
    const realtime = !tl.info || tl.info.pace === "realtime";
    const moving = realtime && (phase() === "walking" || (tl.state && tl.state.walking));
    if (!moving && tl.view.still[camera] === tl.view.shownStill[camera]) {
      tl.view.idle[camera] = true;  // nothing new to show: wait for a step (or a second)
      await new Promise((res) => { tl.view.wake[camera] = res; setTimeout(res, 1000); });
      tl.view.idle[camera] = false;
      continue;
    }
    const wantStill = tl.view.still[camera];
    const [w, h] = VIEW_SIZE[camera];
    try {
      const r = await fetch(`/api/render/${camera}?width=${w}&height=${h}&live=${moving ? 1 : 0}`, { headers: headers(), cache: "no-store" });
      if (!r.ok) { $("view-fps").textContent = "no picture: " + (await r.text()).slice(0, 80); await new Promise((res) => setTimeout(res, 2000)); continue; }
      const url = URL.createObjectURL(await r.blob());
      await new Promise((res) => { img.onload = img.onerror = res; img.src = url; });
      if (last) URL.revokeObjectURL(last);
      last = url;
      tl.view.shownStill[camera] = wantStill;
      tl.view.times[camera].push(performance.now());
      tl.view.all[camera].push(performance.now());
      if (tl.view.all[camera].length > 5000) tl.view.all[camera].splice(0, 1000);
      tl.view.frames[camera] += 1;
    } catch (e) { await new Promise((res) => setTimeout(res, 2000)); }
  }
  tl.view.loops[camera] = false;
}
function renderWalk(w) {  // is the walk keeping real time (with the pictures being drawn beside it)?
  const wall = (w.done - w.accepted) / 1000;
  if (w.duration > 0) $("walk-rtf").textContent = `last walk: ${w.duration.toFixed(1)} s of sim in ${wall.toFixed(1)} s`;
}
function viewStill() { // a state changed: each camera shows one new picture of it
  if (!tl.view.still) return;
  for (const c of Object.keys(VIEW_SIZE)) { tl.view.still[c] += 1; if (tl.view.wake[c]) tl.view.wake[c](); }
}
function viewStart() {
  $("frames").hidden = !$("view-toggle").checked;
  if (!viewWanted()) return;
  for (const c of Object.keys(VIEW_SIZE)) {
    if (!tl.view.loops[c]) { tl.view.loops[c] = true; tl.view.still[c] += 1; viewLoop(c); }
  }
}
tl.view = Object.assign(tl.view, { still: { follow: 0, head: 0 }, shownStill: { follow: -1, head: -1 }, wake: {},
  loops: {}, idle: {}, times: { follow: [], head: [] }, all: { follow: [], head: [] } });
$("view-toggle").addEventListener("change", () => { localStorage.setItem("tl-view", $("view-toggle").checked ? "1" : "0"); viewStart(); });
document.addEventListener("visibilitychange", viewStart);
setInterval(() => {  // frames per second over the last 2 s
  const now = performance.now(), parts = [];
  for (const c of Object.keys(VIEW_SIZE)) {
    tl.view.times[c] = tl.view.times[c].filter((t) => now - t < 2000);
    tl.view.fps[c] = tl.view.times[c].length / 2;
    parts.push(`${c === "follow" ? "3D" : "head"} ${tl.view.fps[c].toFixed(1)} fps`);
  }
  const fast = tl.info && tl.info.pace !== "realtime";
  const moving = phase() === "walking" || (tl.state && tl.state.walking);
  if ($("view-toggle").checked) {
    $("view-fps").textContent = fast ? "a still picture after each step (fast pace)"
      : (moving || tl.view.fps.follow > 0 ? parts.join(" · ") : "standing still: one picture");
  }
}, 1000);

// ---- runs ------------------------------------------------------------------------
async function loadRuns() {
  try {
    const r = await api("GET", "/api/runs?limit=20");
    if (!r.ok) return;
    tl.runs = r.data.rows;
    const ol = $("runs-list");
    ol.innerHTML = "";
    for (const run of tl.runs) {
      const li = document.createElement("li");
      const when = new Date(run.started * 1000).toLocaleString();
      li.textContent = `${run.run_id.slice(0, 8)} · ${when}` + (run.profile ? ` · ${run.profile}` : "") +
        (run.ended ? " · ended" : "");
      li.dataset.run = run.run_id;
      if (run.run_id === (tl.status.run_id || tl.current.run_id)) { li.className = "current"; li.textContent += " · current"; }
      ol.appendChild(li);
    }
  } catch (e) {}
}

// ---- start ------------------------------------------------------------------
function resize() {
  for (const c of [canvas, pcanvas, ccanvas]) fitCanvas(c);
  draw(); drawPolicy(); drawCurves();
}
window.addEventListener("resize", resize);
async function init() {
  for (;;) {
    try {
      const r = await api("GET", "/api/info");
      if (r.status === 401) {
        setConn("lost", "no token");
        banner("This page needs a valid token: open the operator or viewer URL printed by `make up`.");
        renderButtons(); draw(); return;
      }
      if (r.ok) { tl.info = r.data; tl.role = r.data.role; break; }
    } catch (e) { setConn("lost", "gateway unreachable"); banner("The gateway does not answer — retrying…"); }
    await new Promise((res) => setTimeout(res, 1000));
  }
  $("role").textContent = tl.role === "operator" ? "operator" : "viewer";
  const i = tl.info;
  $("setup").textContent = [i.profile, i.fidelity, i.pace].filter(Boolean).join(" · ");
  $("goal-d").textContent = i.goal_distance_m; $("goal-a").textContent = i.goal_angle_deg;
  const saved = localStorage.getItem("tl-view");
  $("view-toggle").checked = saved != null ? saved === "1" : window.innerWidth >= 900;  // off by default on small screens
  renderAll();
  resize();
  connect();
  loadSchedule();
  loadCurves();
  loadRuns();
  viewStart();
}
init();
