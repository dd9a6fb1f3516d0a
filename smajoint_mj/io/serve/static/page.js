// The operator page: live rows over one WebSocket, commands back on it (smajoint_mj/io/serve).
"use strict";
const KEEP = 1000;                       // samples on the plots (10 s at the 10 ms period)
const $ = (id) => document.getElementById(id);
const state = {
  tab: null, holder: null, ended: false, offset: 0, bounds: {},
  rows: 0, lastSeq: -1, gaps: 0, outOfOrder: 0, latencies: [],
  data: { t: [], theta: [], ref: [], shadow: [], dl: [], dr: [], tl: [], tr: [] },
};
window.smajoint = state;                 // the browser tests read it

function plot(el, title, series, yRange) {
  const opts = {
    title, width: Math.min(window.innerWidth - 40, 1100), height: 170,
    scales: { x: { time: false }, y: yRange ? { range: yRange } : {} },
    axes: [{ label: "t, s" }, {}],
    series: [{ label: "t" }, ...series.map(([label, stroke]) => ({ label, stroke, width: 1.5, spanGaps: true }))],
  };
  return new uPlot(opts, [[], ...series.map(() => [])], $(el));
}
const angle = plot("plot-angle", "angle, deg",
  [["θ measured", "#2a9d2a"], ["θ reference", "#777"], ["θ shadow twin", "#000"]]);
const duty = plot("plot-duty", "duty", [["left", "#d62728"], ["right", "#1f77b4"]], [0, 1]);
const temp = plot("plot-temp", "wire temperature, °C", [["left", "#d62728"], ["right", "#1f77b4"]]);

function push(key, v) {
  const a = state.data[key];
  a.push(v === undefined ? null : v);
  if (a.length > KEEP) a.shift();
}
function onRow(m) {
  const received = performance.timeOrigin + performance.now();   // this machine's clock, ms
  if (!m.history) {                      // a live row: its tick -> this page, on the one machine clock
    state.latencies.push(received - m.wall_ms);
    if (state.latencies.length > 100000) state.latencies.shift();
  }
  if (state.lastSeq >= 0) {
    if (m.seq <= state.lastSeq) state.outOfOrder += 1;
    else if (m.seq !== state.lastSeq + 1) state.gaps += 1;
  }
  state.lastSeq = Math.max(state.lastSeq, m.seq);
  state.rows += 1;
  push("t", m.t); push("theta", m.theta_deg); push("ref", m.theta_ref_deg); push("shadow", m.theta_shadow_deg);
  push("dl", m.duty_left); push("dr", m.duty_right); push("tl", m.temp_left_c); push("tr", m.temp_right_c);
  state.last = m;
}
let drawn = -1;
function draw() {
  if (state.rows !== drawn && state.last) {
    drawn = state.rows;
    const d = state.data;
    angle.setData([d.t, d.theta, d.ref, d.shadow]);
    duty.setData([d.t, d.dl, d.dr]);
    temp.setData([d.t, d.tl, d.tr]);
    const m = state.last;
    const f = (v, n) => (v === undefined ? "–" : v.toFixed(n));
    $("readout").textContent = `t ${f(m.t, 2)} s   θ ${f(m.theta_deg, 2)} deg   ref ${f(m.theta_ref_deg, 2)} deg   ` +
      `duty ${f(m.duty_left, 3)} / ${f(m.duty_right, 3)}` +
      (m.theta_shadow_deg !== undefined ? `   shadow ${f(m.theta_shadow_deg, 2)} deg` : "") +
      (m.temp_left_c !== undefined ? `   wires ${f(m.temp_left_c, 1)} / ${f(m.temp_right_c, 1)} °C` : "");
    $("plot-angle").dataset.samples = String(state.rows);
  }
  requestAnimationFrame(draw);
}

function say(text, refused) {
  $("message").textContent = text;
  $("message").className = refused ? "refused" : "";
}
function controlling() { return state.tab !== null && state.holder === state.tab && !state.ended; }
function updateRole() {
  const mine = controlling();
  $("role").textContent = state.ended ? "" : mine ? "you control this run" :
    state.holder ? "watching (read-only): another tab controls this run" : "watching: nobody controls this run";
  // enabled once the server has said who this tab is: a click before that would go nowhere
  $("take").disabled = state.ended || state.holder !== null || state.tab === null || ws.readyState !== WebSocket.OPEN;
  $("release").disabled = !mine;
  $("stop").disabled = !mine;
  $("setpoint").disabled = $("apply-setpoint").disabled = !mine || !state.setpoint;
  for (const el of document.querySelectorAll("#gains input")) el.disabled = !mine;
  $("apply-gains").disabled = !mine || Object.keys(state.bounds).length === 0;
}
function gainInputs(bounds, current) {
  const box = $("gains");
  box.textContent = "";
  for (const [name, [lo, hi, unit]] of Object.entries(bounds)) {
    const label = document.createElement("label");
    label.title = `${lo} .. ${hi} ${unit}`;
    label.append(`${name} `);
    const input = document.createElement("input");
    input.id = `gain-${name}`; input.type = "number"; input.step = "any";
    const v = current[name];
    input.value = v === undefined || v === null ? "" : String(v);
    label.append(input);
    box.append(label);
  }
}

const ws = new WebSocket(`ws://${location.host}/ws`);
function send(m) {
  if (ws.readyState !== WebSocket.OPEN) { say("not connected to the run", true); return; }
  ws.send(JSON.stringify(m));
}
function ping() {                        // the fastest round trip so far gives the clock offset
  if (ws.readyState === WebSocket.OPEN) send({ type: "ping", t0: performance.timeOrigin + performance.now() });
}
ws.onopen = () => { $("state").textContent = "live"; ping(); setInterval(ping, 500); };
ws.onclose = () => { if (!state.ended) $("state").textContent = "disconnected"; updateRole(); };
ws.onmessage = (ev) => {
  const m = JSON.parse(ev.data);
  if (m.type === "row") onRow(m);
  else if (m.type === "hello") {
    state.tab = m.tab; state.holder = m.holder; state.setpoint = m.setpoint; state.bounds = m.bounds;
    $("run-name").textContent = m.run.name;
    gainInputs(m.bounds, m.run.gains || {});
    updateRole();
  } else if (m.type === "pong") {
    const t1 = performance.timeOrigin + performance.now();
    const rtt = t1 - m.t0;
    if (state.rtt === undefined || rtt < state.rtt) { state.rtt = rtt; state.offset = m.server_ms - (m.t0 + t1) / 2; }
  } else if (m.type === "control") {
    state.holder = m.holder; updateRole();
  } else if (m.type === "ack") {
    say(`${m.action}: sent to the run`, false);
  } else if (m.type === "refused") {
    say(`${m.action} refused: ${m.message}`, true);
  } else if (m.type === "alarm") {
    const p = document.createElement("div"); p.textContent = m.line; $("alarms").append(p);
  } else if (m.type === "end") {
    state.ended = true; state.end = m;
    $("state").textContent = m.stopped_by === "operator" ? "stopped" : m.error ? "ended with an error" :
      m.interrupted ? `interrupted (${m.stopped_by})` : "finished";
    updateRole();
  }
};
$("take").onclick = () => send({ type: "take" });
$("release").onclick = () => send({ type: "release" });
$("stop").onclick = () => { state.stopClickMs = performance.timeOrigin + performance.now(); send({ type: "stop" }); };
$("apply-setpoint").onclick = () => send({ type: "setpoint", value: parseFloat($("setpoint").value) });
$("apply-gains").onclick = () => {
  const value = {};
  for (const name of Object.keys(state.bounds)) {
    const text = $(`gain-${name}`).value.trim();
    if (text !== "") value[name] = parseFloat(text);
  }
  send({ type: "gains", value });
};
setInterval(() => { $("clock").textContent = new Date().toLocaleTimeString(); }, 1000);
requestAnimationFrame(draw);
