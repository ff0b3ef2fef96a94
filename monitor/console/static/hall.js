// the hall: every rig a tile coloured by its worst state
"use strict";

function channelLine(ch) {
  const mode = ch.mode ? ch.mode + (ch.bin ? " at " + ch.bin : "") : "";
  const lag = ch.lag == null ? "" : "lag " + ch.lag.toFixed(2) + " s";
  const health = [ch.health, ch.storage].filter(x => x).join(", ");
  return [ch.channel, ch.level, mode, health, lag].filter(x => x).join(" · ");
}

function renderHall(fleet) {
  const tiles = document.getElementById("tiles");
  tiles.replaceChildren();
  let active = 0;
  for (const rig of fleet.rigs) {
    const state = worst(rig);
    const seen = rig.alive ? "alive" : "gone " + ago(rig.last_seen);
    const tile = el("a", {class: "tile " + state, href: "/rig/" + encodeURIComponent(rig.rig)},
      el("div", {class: "name"}, rig.rig),
      el("div", {class: "line"}, `${state} · ${seen}`),
      el("div", {class: "line"}, rig.operating_text || "operating point unknown"));
    tile.dataset.rig = rig.rig; tile.dataset.state = state; tile.dataset.seen = seen;
    for (const ch of rig.channels) {
      active += ch.active.length;
      tile.append(el("div", {class: "line wrap", title: ch.note || ""}, channelLine(ch)));
      for (const a of ch.active) tile.append(el("div", {class: "line"}, "▲ " + ch.channel + " " + a.text));
    }
    tiles.append(tile);
  }
  document.getElementById("summary").textContent =
    `${fleet.rigs.length} rigs, ${active} active alarms`;
  document.body.dataset.version = fleet.version;
}

header().then(() => live("", {fleet: renderHall}));
