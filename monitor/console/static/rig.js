// a rig: its channels, each band's features against the learned baseline and the limits, live
"use strict";

const RIG = decodeURIComponent(location.pathname.split("/")[2]);
const FEATURES = ["peak", "p2p", "rms"];

function gauge(value, base, limits) {
  const [alert, danger] = limits || [null, null];
  const top = 1.2 * Math.max(...[value, danger, alert, 2 * (base || 0)].filter(x => x != null && isFinite(x)), 1e-12);
  const g = el("span", {class: "gauge"});
  if (value != null) {
    const cls = danger != null && value >= danger ? "danger" : alert != null && value >= alert ? "alert" : "";
    g.append(el("span", {class: "fill " + cls, style: `width:${Math.min(100, 100 * value / top)}%`}));
  }
  for (const [v, cls] of [[base, "base"], [alert, "alert"], [danger, "danger"]]) {
    if (v != null && isFinite(v)) g.append(el("span", {class: "mark " + cls, style: `left:${100 * v / top}%`}));
  }
  return g;
}

function bandTable(rig, ch, feats) {
  const limits = (rig.thresholds || {})[ch.channel] || {};
  const bases = (rig.baselines || {})[ch.channel] || {};
  const bands = feats ? feats.bands : Object.keys(limits);
  const table = el("table", {class: "bands"},
    el("tr", {}, el("th", {}, "band"), ...FEATURES.map(f =>
      el("th", {}, f + " (value / baseline / alert / danger)"))));
  bands.forEach((band, i) => {
    const row = el("tr", {"data-band": band}, el("td", {}, band));
    for (const f of FEATURES) {
      const value = feats ? feats[f][i] : null;
      const base = (bases[band] || {})[f];
      const lim = (limits[band] || {})[f];
      const href = `/rig/${encodeURIComponent(RIG)}/${encodeURIComponent(ch.channel)}?band=${band}&feature=${f}`;
      const cell = el("td", {"data-feature": f},
        el("a", {href, title: "trend"}, fmt(value) || "–"), " / ", fmt(base) || "–", " / ",
        fmt(lim && lim[0]) || "–", " / ", fmt(lim && lim[1]) || "–", gauge(value, base, lim));
      cell.dataset.value = value ?? "";
      row.append(cell);
    }
    table.append(row);
  });
  return table;
}

// the heads and alarm lists are drawn again only when they change (buttons stay put under
// the pointer); the band tables follow every update
let drawn = "";

function channelHead(ch) {
  const section = el("section", {class: "channel", "data-channel": ch.channel},
    el("div", {class: "head"},
      el("h2", {}, ch.channel),
      el("span", {class: "lv-" + (ch.level || "")}, ch.level || "state unknown"),
      el("span", {}, ch.mode ? ch.mode + (ch.bin ? " at " + ch.bin : "") : ""),
      el("span", {class: "muted"}, ch.note || ""),
      el("span", {}, ch.health || ""),
      el("span", {class: "lag"}),
      el("button", {class: "cmd", "data-cmd": "ack-channel", onclick: () => command(RIG, "ack", {channel: ch.channel})}, "acknowledge channel"),
      el("button", {class: "cmd", "data-cmd": "learn", onclick: () => command(RIG, "learn", {channel: ch.channel})}, "learn this bin"),
      el("button", {class: "cmd", "data-cmd": "forget", onclick: () => {
        if (confirm(`Forget every learned baseline of ${RIG} ${ch.channel}?`)) command(RIG, "forget", {channel: ch.channel});
      }}, "forget baselines")));
  if (ch.active.length) {
    const list = el("table", {class: "active"}, el("tr", {}, el("th", {}, "active alarm"), el("th", {}, "reason"), el("th", {}, "")));
    for (const a of ch.active) {
      list.append(el("tr", {"data-alarm": a.id}, el("td", {class: "lv-" + a.level}, a.text), el("td", {}, a.reason || ""),
        el("td", {}, el("button", {class: "cmd", "data-cmd": "ack-alarm", onclick: () => command(RIG, "ack", {id: a.id})}, "acknowledge"))));
    }
    section.append(list);
  }
  section.append(el("div", {class: "bandbox"}));
  return section;
}

function renderRig(rig) {
  document.getElementById("summary").textContent =
    `${rig.alive ? "alive" : "gone " + ago(rig.last_seen)} · ${rig.operating_text || "operating point unknown"} · ${worst(rig)}`;
  const box = document.getElementById("channels");
  const key = JSON.stringify(rig.channels.map(ch => [ch.channel, ch.level, ch.mode, ch.bin, ch.note, ch.health,
                                                     ch.active.map(a => [a.id, a.text])]));
  if (key !== drawn) {
    box.replaceChildren(...rig.channels.map(channelHead));
    drawn = key;
  }
  for (const ch of rig.channels) {
    const section = box.querySelector(`section[data-channel="${CSS.escape(ch.channel)}"]`);
    const feats = (rig.features || {})[ch.channel];
    section.querySelector(".lag").textContent = ch.lag == null ? "" : "lag " + ch.lag.toFixed(2) + " s";
    section.querySelector(".bandbox").replaceChildren(bandTable(rig, ch, feats));
    section.dataset.t = feats ? feats.t : "";
  }
  document.body.dataset.version = rig.version;
}

document.getElementById("title").textContent = RIG;
document.title = "gearwatch console: " + RIG;
document.getElementById("rigbar").append(
  el("button", {class: "cmd", "data-cmd": "ack-rig", onclick: () => command(RIG, "ack", {})}, "acknowledge every alarm of the rig"),
  el("a", {href: "/alarms?rig=" + encodeURIComponent(RIG)}, "alarm history"));
header().then(() => live("?rig=" + encodeURIComponent(RIG), {rig: renderRig}));
