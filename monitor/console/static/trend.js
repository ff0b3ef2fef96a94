// a channel's trend: any span from a minute to a year, from the rig's trend queryable
"use strict";

const [, , RIG_, CHANNEL_] = location.pathname.split("/");
const RIG = decodeURIComponent(RIG_), CHANNEL = decodeURIComponent(CHANNEL_);
const params = new URLSearchParams(location.search);
const SPANS = {"1 min": 60, "1 h": 3600, "1 d": 86400, "1 week": 7 * 86400, "30 d": 30 * 86400,
               "1 year": 365 * 86400};
const ALARM_COLOURS = {normal: "#1a7f37", alert: "#d97706", danger: "#c62828", sensor_fault: "#7b1fa2"};
const state = {band: params.get("band") || "d1", feature: params.get("feature") || "peak",
               end: null, span: Number(params.get("span")) || 86400, alarms: []};
let plot = null;

// the limits in force at each time of the series: a step function of their changes
function stepped(t, limits, key) {
  const out = new Array(t.length).fill(null);
  let j = -1;
  for (let i = 0; i < t.length; i++) {
    while (j + 1 < limits.t.length && limits.t[j + 1] <= t[i]) j++;
    if (j >= 0) out[i] = limits[key][j];
  }
  return out;
}

function alarmLines(u) {
  const ctx = u.ctx, top = u.bbox.top, height = u.bbox.height;
  ctx.save();
  ctx.lineWidth = 2 * devicePixelRatio;
  for (const a of state.alarms) {
    const x = u.valToPos(a.t, "x", true);
    if (x < u.bbox.left || x > u.bbox.left + u.bbox.width) continue;
    ctx.strokeStyle = ALARM_COLOURS[a.level] || "#555";
    ctx.beginPath(); ctx.moveTo(x, top); ctx.lineTo(x, top + height); ctx.stroke();
  }
  ctx.restore();
}

function draw(reply) {
  const t = reply.t, lim = reply.limits;
  const data = [t, reply.min, reply.mean, reply.max, stepped(t, lim, "alert"), stepped(t, lim, "danger")];
  state.alarms = (reply.alarms || []).filter(a => a.band == null || (a.band === state.band && (a.feature == null || a.feature === state.feature)));
  const width = Math.max(600, document.getElementById("chart").clientWidth - 10);
  const opts = {
    width, height: 420, title: `${RIG} ${CHANNEL} ${state.band} ${state.feature}`,
    cursor: {drag: {x: true, y: false, setScale: false}},
    scales: {x: {time: true}},
    series: [{},
      {label: "min", stroke: "#90caf9", width: 1},
      {label: "mean", stroke: "#1565c0", width: 1.5},
      {label: "max", stroke: "#0d47a1", width: 1},
      {label: "alert", stroke: "#d97706", dash: [6, 4], width: 1.5},
      {label: "danger", stroke: "#c62828", dash: [6, 4], width: 1.5}],
    hooks: {draw: [alarmLines], setSelect: [u => {
      if (u.select.width < 5) return;
      const lo = u.posToVal(u.select.left, "x"), hi = u.posToVal(u.select.left + u.select.width, "x");
      u.setSelect({left: 0, width: 0}, false);
      state.end = hi; state.span = Math.max(60, hi - lo);
      load();
    }]},
  };
  if (plot) plot.destroy();
  plot = new uPlot(opts, data, document.getElementById("chart"));
  plot.setScale("x", {min: reply.from, max: reply.to});
}

async function load() {
  const started = performance.now();
  const end = state.end ?? Date.now() / 1000;
  const q = new URLSearchParams({band: state.band, feature: state.feature, from: end - state.span, to: end});
  const summary = document.getElementById("summary");
  try {
    const reply = await getJSON(`/api/trend/${encodeURIComponent(RIG)}/${encodeURIComponent(CHANNEL)}?${q}`);
    draw(reply);
    const ms = performance.now() - started;
    summary.textContent = `${when(reply.from)} – ${when(reply.to)} · level ${reply.level} · ` +
      `${reply.t.length} points · ${state.alarms.length} alarms · ${ms.toFixed(0)} ms`;
    Object.assign(document.body.dataset, {level: reply.level, points: reply.t.length,
                                          alarms: state.alarms.length, ms: ms.toFixed(0),
                                          loaded: String(Number(document.body.dataset.loaded || 0) + 1)});
  } catch (e) {
    summary.textContent = "";
    summary.append(el("span", {class: "error"}, e.message));
    document.body.dataset.error = e.message;
  }
}

function toolbar() {
  const bar = document.getElementById("toolbar");
  const band = el("input", {id: "band", size: 4, value: state.band});
  const feature = el("select", {id: "feature"}, ...["peak", "p2p", "rms"].map(f => el("option", {value: f}, f)));
  feature.value = state.feature;
  const pick = () => { state.band = band.value.trim(); state.feature = feature.value; load(); };
  band.addEventListener("change", pick); feature.addEventListener("change", pick);
  bar.append("band", band, "feature", feature);
  for (const [name, s] of Object.entries(SPANS)) {
    bar.append(el("button", {"data-span": s, onclick: () => { state.span = s; state.end = null; load(); }}, name));
  }
  const shift = k => { state.end = (state.end ?? Date.now() / 1000) + k * state.span / 2; load(); };
  bar.append(el("button", {id: "back", onclick: () => shift(-1)}, "◀"),
             el("button", {id: "forward", onclick: () => shift(1)}, "▶"),
             el("button", {id: "out", onclick: () => { state.span = Math.min(365 * 86400, state.span * 4); load(); }}, "zoom out"),
             el("button", {id: "now", onclick: () => { state.end = null; load(); }}, "now"),
             el("a", {href: "/rig/" + encodeURIComponent(RIG)}, "back to " + RIG));
}

document.getElementById("title").textContent = `${RIG} · ${CHANNEL}`;
toolbar();
header().then(() => { live("?view=commands", {}); load(); });
