// gearwatch console: what every page shares (header, login, command feed, live events)
"use strict";

const LEVELS = ["normal", "alert", "danger", "sensor_fault"];

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (v !== null && v !== undefined) e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(c ?? ""));
  return e;
}

async function getJSON(url) {
  const reply = await fetch(url, {cache: "no-store"});
  const body = await reply.json();
  if (!reply.ok) throw new Error(body.error || reply.statusText);
  return body;
}

async function postJSON(url, data) {
  const reply = await fetch(url, {method: "POST", headers: {"Content-Type": "application/json"},
                                  body: JSON.stringify(data)});
  const body = await reply.json();
  if (!reply.ok) throw new Error(body.error || reply.statusText);
  return body;
}

function ago(seconds) {
  if (seconds < 90) return Math.round(seconds) + " s";
  if (seconds < 5400) return Math.round(seconds / 60) + " min";
  if (seconds < 129600) return Math.round(seconds / 3600) + " h";
  return Math.round(seconds / 86400) + " d";
}

function when(t) { return new Date(t * 1000).toLocaleString(); }

function fmt(v) {
  if (v === null || v === undefined || !isFinite(v)) return "";
  const a = Math.abs(v);
  return a !== 0 && (a < 0.01 || a >= 1e4) ? v.toExponential(2) : v.toPrecision(3);
}

// the worst level of a rig: its channels' states and active alarms; "gone" when not alive
function worst(rig) {
  if (!rig.alive) return "gone";
  let w = -1;
  for (const ch of rig.channels) {
    for (const lv of [ch.level, ...ch.active.map(a => a.level)]) {
      if (lv) w = Math.max(w, LEVELS.indexOf(lv));
    }
  }
  return w < 0 ? "unknown" : LEVELS[w];
}

const me = {user: null, operator: null, logins: false};

function commandText(o) {
  const r = o.request || {};
  const what = o.command === "learn" ? (r.forget ? "forget" : "learn") : "acknowledge";
  const target = r.id || [r.channel, r.band, r.feature, r.bin].filter(x => x).join(" ")
    || "everything";
  return `${o.rig}: ${what} ${target} by ${o.by}: ${o.outcome}` + (o.detail ? ` (${o.detail})` : "");
}

function showOutcome(o) {
  const feed = document.getElementById("feed");
  const item = el("div", {class: "item " + o.outcome}, commandText(o));
  item.dataset.ref = (o.request || {}).ref || "";
  item.dataset.outcome = o.outcome;
  feed.prepend(item);
  while (feed.children.length > 6) feed.lastChild.remove();
}

// a command from the page: its outcome shown in the feed (and returned)
async function command(rig, kind, fields) {
  if (!me.user) { location.href = "/login?next=" + encodeURIComponent(location.pathname); return; }
  try {
    const outcome = await postJSON("/api/command", {rig, command: kind, ...fields});
    if (outcome.outcome === "unanswered") showOutcome(outcome);  // no rig published it
    return outcome;
  } catch (e) {
    showOutcome({rig, command: kind, by: me.operator, request: fields, outcome: "refused",
                 detail: e.message});
  }
}

async function header() {
  const nav = el("header", {},
    el("a", {class: "brand", href: "/"}, "gearwatch console"),
    el("a", {href: "/"}, "hall"), el("a", {href: "/alarms"}, "alarm history"),
    el("span", {id: "who"}));
  document.body.prepend(nav);
  document.body.append(el("div", {id: "feed"}));
  Object.assign(me, await getJSON("/api/me"));
  const who = document.getElementById("who");
  if (me.user) {
    who.append(`${me.user} (operator ${me.operator}) `,
      el("button", {onclick: async () => { await postJSON("/api/logout", {}); location.reload(); }},
         "log out"));
  } else if (me.logins) {
    who.append(el("a", {href: "/login?next=" + encodeURIComponent(location.pathname)}, "log in"));
  } else {
    who.append("view only");
  }
  document.body.dataset.ready = "1";
}

// the live stream: handlers by event name; every page shows the command outcomes
function live(query, handlers) {
  const events = new EventSource("/api/events" + query);
  for (const [name, fn] of Object.entries(handlers)) {
    events.addEventListener(name, e => fn(JSON.parse(e.data)));
  }
  events.addEventListener("command", e => showOutcome(JSON.parse(e.data)));
  return events;
}
