// The study page: consent, instructions, then the drive. The server runs the session; the page draws each
// decision's scene, shows the advice, and sends the key pressed (with its reaction time) for that decision.
"use strict";
const ARROWS = ["←", "↑", "→"];
const KEYS = { ArrowLeft: 0, ArrowUp: 1, ArrowRight: 2 };
const $ = (id) => document.getElementById(id);
const state = { ws: null, road: null, scene: null, step: null, shownAt: 0, interval: 1000, paused: false,
                waiting: false, recommendation: null, chosen: null, timer: null };

function show(id) {
  for (const screen of document.querySelectorAll(".screen")) screen.classList.toggle("hidden", screen.id !== id);
}

async function init() {
  const about = await (await fetch("/api/study")).json();
  $("consent-text").textContent = about.consent;
  $("instructions-text").textContent = about.instructions;
  $("no-key-text").textContent = about.no_key;
  $("no-key-short").textContent = about.no_key;
  const code = new URLSearchParams(location.search).get("participant");
  if (code) $("participant").value = code;
  $("agree").onclick = () => {
    const participant = $("participant").value.trim();
    if (!/^[A-Za-z0-9_-]{1,64}$/.test(participant)) {
      $("consent-error").textContent = "Please type your participant code (letters, digits, _ and - only).";
      return;
    }
    state.participant = participant;
    show("instructions-screen");
  };
  $("start").onclick = start;
}

function send(message) { state.ws.send(JSON.stringify(message)); }

function start() {
  document.activeElement.blur();
  show("drive-screen");
  const protocol = location.protocol === "https:" ? "wss:" : "ws:";
  state.ws = new WebSocket(`${protocol}//${location.host}/ws`);
  state.ws.onopen = () => send({ type: "start", participant: state.participant, consent: true });
  state.ws.onmessage = (event) => receive(JSON.parse(event.data));
  state.ws.onclose = (event) => {
    if (!state.done) overlay(`The connection closed${event.reason ? ": " + event.reason : ""}.`);
  };
}

function overlay(text) {
  $("overlay").classList.toggle("hidden", text === null);
  if (text !== null) $("overlay-text").textContent = text;
}

function receive(message) {
  if (message.type === "session") {
    state.road = message.road;
  } else if (message.type === "ready") {
    state.waiting = true;
    state.step = null;
    const kind = message.advice ? "with advice (magenta arrow)" : "without advice";
    const last = state.lastResult ? state.lastResult + "\n\n" : "";
    overlay(`${last}Block ${message.block_index + 1}, ${kind}: episode ${message.episode_in_block + 1} of ` +
            `${message.episodes_in_block}.\nPress Space to start.`);
  } else if (message.type === "scene") {
    overlay(null);
    state.scene = message.scene;
    state.step = message.step;
    state.recommendation = message.recommendation;
    state.allowed = message.allowed;
    state.interval = message.interval_ms;
    state.chosen = null;
    state.shownAt = performance.now();
    state.paused = false;
    draw();
    panel();
    document.dispatchEvent(new CustomEvent("study:scene", { detail: message }));
  } else if (message.type === "paused") {
    overlay("Paused. Press P to resume.");
  } else if (message.type === "episode_end") {
    state.scene = message.scene;
    state.step = null;
    draw();
    const outcome = message.crashed ? "You crashed." : message.reached_stop_line
      ? `You reached the stop line in ${message.travel_time.toFixed(1)} s.` : "Time is up.";
    state.lastResult = `${outcome} Score ${message.return.toFixed(1)}.`;
  } else if (message.type === "done") {
    state.done = true;
    show("done-screen");
  }
  if (message.type !== "scene") document.dispatchEvent(new CustomEvent("study:" + message.type, { detail: message }));
}

function panel() {
  const advice = $("advice");
  advice.textContent = state.recommendation === null ? "–" : ARROWS[state.recommendation];
  advice.classList.toggle("none", state.recommendation === null);
  const decision = $("decision");
  decision.textContent = ARROWS[state.chosen === null ? 1 : state.chosen];
  decision.classList.toggle("pending", state.chosen === null);
  const s = state.scene;
  const toStop = Math.max(0, state.road.road_length - s.x[s.ego]);
  $("status").textContent = `${s.ego_speed_kmh.toFixed(0)} km/h · lane ${s.ego_lane + 1} · ` +
    `${toStop.toFixed(0)} m to the stop line · ${s.time.toFixed(0)} s`;
  clearInterval(state.timer);
  state.timer = setInterval(() => {
    const left = state.paused ? 1 : Math.max(0, 1 - (performance.now() - state.shownAt) / state.interval);
    $("timer-bar").style.width = `${100 * left}%`;
  }, 30);
}

document.addEventListener("keydown", (event) => {
  if (!state.ws) return;
  if (event.key === " " && state.waiting) {
    state.waiting = false;
    send({ type: "continue" });
    event.preventDefault();
  } else if ((event.key === "p" || event.key === "P") && state.step !== null) {
    send({ type: state.paused ? "resume" : "pause" });
    state.paused = !state.paused;
  } else if (event.key in KEYS && state.step !== null && !state.paused) {
    state.chosen = KEYS[event.key];
    send({ type: "action", step: state.step, action: state.chosen,
           reaction_ms: Math.round(performance.now() - state.shownAt) });
    panel();
    event.preventDefault();
  }
});

// ----------------------------------------------------------------- the scene (world metres -> canvas pixels)
function draw() {
  const canvas = $("scene"), ctx = canvas.getContext("2d"), r = state.road, s = state.scene;
  const w = r.lane_width, n = r.lanes_count, W = canvas.width, H = canvas.height;
  const top = -1.5 * w - 1, bottom = (n - 0.5) * w + 1, scale = H / (bottom - top);
  const length = W / scale, x0 = s.x[s.ego] - 0.3 * length;
  const px = (x) => (x - x0) * scale, py = (y) => (y - top) * scale;
  const rect = (xa, xb, ya, yb, color) => { ctx.fillStyle = color; ctx.fillRect(px(xa), py(ya), (xb - xa) * scale, (yb - ya) * scale); };
  const solidStart = r.road_length - r.solid_zone_length;
  ctx.fillStyle = "#466e3c"; ctx.fillRect(0, 0, W, H);
  rect(-r.entrance_upstream_length, r.road_length, -0.5 * w, (n - 0.5) * w, "#55555a");
  rect(-r.entrance_upstream_length, r.road_length, (n - r.right_turn_lanes - 0.5) * w, (n - 0.5) * w, "#7d6446");
  rect(-r.entrance_upstream_length, r.merge_zone_end, -1.5 * w, -0.5 * w, "#55555a");
  rect(r.merge_zone_start, r.merge_zone_end, -1.5 * w, -0.5 * w, "#465a7d");
  rect(r.road_length, r.road_length + 14, -1.5 * w - 1, bottom, "#4b4b50");
  const line = (xa, xb, y, dashed, width) => {
    ctx.strokeStyle = "#ebebeb"; ctx.lineWidth = Math.max(1, width * scale);
    ctx.setLineDash(dashed ? [3 * scale, 6 * scale] : []);
    ctx.beginPath(); ctx.moveTo(px(xa), py(y)); ctx.lineTo(px(xb), py(y)); ctx.stroke();
  };
  const start = -r.entrance_upstream_length;
  line(start, r.road_length, (n - 0.5) * w, false, 0.15);
  line(start, r.merge_zone_start, -0.5 * w, false, 0.15);
  line(r.merge_zone_start, r.merge_zone_end, -0.5 * w, true, 0.15);
  line(r.merge_zone_end, r.road_length, -0.5 * w, false, 0.15);
  line(start, r.merge_zone_end, -1.5 * w, false, 0.15);
  for (let k = 0; k < n - 1; k++) {
    line(start, solidStart, (k + 0.5) * w, true, 0.15);
    line(solidStart, r.road_length, (k + 0.5) * w, false, 0.25);
  }
  ctx.setLineDash([]);
  rect(r.road_length, r.road_length + 0.6, -0.5 * w, (n - 0.5) * w, "#ffffff");
  ctx.fillStyle = "#ffffff"; ctx.font = `${Math.round(0.45 * w * scale)}px sans-serif`;
  ctx.fillText("STOP", px(r.road_length) - 3.2 * w * scale / 2, py(-0.9 * w));
  for (let i = 0; i < s.x.length; i++) {
    const color = s.crashed[i] ? "#e61e1e" : i === s.ego ? "#32c800" : s.destinations[i] === 1 ? "#ffaa00" : "#64c8ff";
    ctx.save();
    ctx.translate(px(s.x[i]), py(s.lateral[i]));
    ctx.rotate(s.heading[i]);
    const L = r.vehicle_length * scale, V = r.vehicle_width * scale;
    ctx.fillStyle = color; ctx.fillRect(-L / 2, -V / 2, L, V);
    ctx.lineWidth = i === s.ego ? 3 : 1; ctx.strokeStyle = i === s.ego ? "#ffffff" : "#191919";
    ctx.strokeRect(-L / 2, -V / 2, L, V);
    ctx.restore();
  }
  if (state.recommendation !== null && state.step !== null) {
    ctx.fillStyle = "#ff00ff"; ctx.font = `bold ${Math.round(1.2 * w * scale)}px sans-serif`;
    ctx.fillText(ARROWS[state.recommendation], px(s.x[s.ego]) - 0.4 * w * scale, py(s.lateral[s.ego] - 0.9 * w));
  }
}

init();
