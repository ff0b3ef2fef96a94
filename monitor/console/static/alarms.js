// the alarm history: the rigs' alarms and commands queryables, filtered and paged
"use strict";

const form = document.getElementById("filters");
const query = new URLSearchParams(location.search);
let page = Number(query.get("page") || 0), pages = 1;

for (const name of ["rig", "channel", "level"]) {
  if (query.get(name)) document.getElementById("f-" + name).value = query.get(name);
}

function unix(input) {
  return input.value ? String(new Date(input.value).getTime() / 1000) : "";
}

function row(item) {
  if (item.kind === "command") {
    const r = item.request || {};
    const what = item.command === "learn" ? (r.forget ? "forget" : "learn") : "acknowledge";
    const target = r.id || [r.band, r.feature, r.bin].filter(x => x).join(" ");
    return el("tr", {"data-kind": "command", "data-outcome": item.outcome},
      el("td", {}, when(item.wall_time)), el("td", {}, item.rig), el("td", {}, r.channel || ""),
      el("td", {}, `${what} ${target}`.trim()),
      el("td", {class: "outcome-" + item.outcome}, item.outcome),
      el("td", {}, `${item.by}${item.detail ? ": " + item.detail : ""}`));
  }
  const what = [item.band || "channel", item.feature, item.ratio == null ? "" : "×" + item.ratio.toFixed(2)]
    .filter(x => x).join(" ");
  return el("tr", {"data-kind": "alarm", "data-alarm": item.id},
    el("td", {}, when(item.wall_time)), el("td", {}, item.rig), el("td", {}, item.channel),
    el("td", {}, what), el("td", {class: "lv-" + item.level}, `${item.previous} → ${item.level}`),
    el("td", {}, item.reason || ""));
}

async function show() {
  const q = new URLSearchParams({rig: form.rig.value.trim(), channel: form.channel.value.trim(),
                                 level: form.level.value, from: unix(form.from), to: unix(form.to),
                                 page: String(page)});
  const summary = document.getElementById("summary");
  try {
    const reply = await getJSON("/api/history?" + q);
    pages = reply.pages;
    document.getElementById("rows").replaceChildren(...reply.items.map(row));
    document.getElementById("pageno").textContent = ` page ${reply.page + 1} of ${reply.pages} `;
    summary.textContent = `${reply.total} entries`;
    document.body.dataset.total = reply.total;
    document.body.dataset.loaded = String(Number(document.body.dataset.loaded || 0) + 1);
  } catch (e) {
    summary.textContent = "";
    summary.append(el("span", {class: "error"}, e.message));
  }
}

form.addEventListener("submit", e => { e.preventDefault(); page = 0; show(); });
document.getElementById("prev").addEventListener("click", () => { if (page > 0) { page--; show(); } });
document.getElementById("next").addEventListener("click", () => { if (page + 1 < pages) { page++; show(); } });
header().then(() => { live("?view=commands", {command: () => show()}); show(); });
