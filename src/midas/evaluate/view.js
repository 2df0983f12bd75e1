// midas view: opens a task-level of the results table into its episodes as cards, with filters.
// The data is the JSON in #midas-data (written by midas.evaluate.view); nothing is fetched.
"use strict";
(function () {
  const data = JSON.parse(document.getElementById("midas-data").textContent);
  const panel = document.getElementById("episodes");
  const state = { key: null, failed: false, reason: "", dragged: "", shown: 0, rows: [] };

  function el(tag, attrs, ...kids) {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === "class") node.className = v;
      else if (k === "text") node.textContent = v;
      else node.setAttribute(k, v);
    }
    for (const kid of kids) if (kid !== null && kid !== undefined) node.append(kid);
    return node;
  }

  function promptOf(key, i) {
    return (data.prompts[key] || {})[String(i)];
  }

  // One row per episode index, with each run's episode of that index (or null).
  function episodeRows(key) {
    const cell = data.cells[key];
    const byIndex = new Map();
    cell.runs.forEach((run, k) => {
      for (const ep of run ? run.episodes : []) {
        if (!byIndex.has(ep.i)) byIndex.set(ep.i, new Array(cell.runs.length).fill(null));
        byIndex.get(ep.i)[k] = ep;
      }
    });
    return [...byIndex.keys()].sort((a, b) => a - b).map((i) => ({ i, eps: byIndex.get(i) }));
  }

  function matches(ep, p) {
    if (!ep) return false;
    if (state.failed && ep.ok) return false;
    if (state.reason && `${ep.outcome}: ${ep.reason}` !== state.reason) return false;
    if (state.dragged && !(p && p.dragged && p.dragged.includes(state.dragged))) return false;
    return true;
  }

  function promptNode(key, i) {
    const p = promptOf(key, i);
    if (!p) {
      return el("p", { class: "missing", text: `prompt not rebuilt: midas view rebuilds ${data.prompts_per_task} episodes per task-level (--prompts N)` });
    }
    if (p.error) return el("p", { class: "missing", text: p.error });
    const node = el("p", { class: "prompt" });
    for (const part of p.text.split(/(\{[^{}]+\})/)) {
      const m = part.match(/^\{([^{}]+)\}$/);
      if (m && p.images[m[1]]) node.append(el("img", { src: p.images[m[1]], alt: m[1], title: m[1], loading: "lazy" }));
      else node.append(part);
    }
    if (p.dragged && p.dragged.length) node.append(el("span", { class: "dragged", text: ` (dragged: ${p.dragged.join(", ")})` }));
    return node;
  }

  function card(ep, k) {
    const run = data.runs[k];
    if (!ep) return el("div", { class: "card none", text: `${run.label}: no episode` });
    const node = el("div", { class: `card ${ep.ok ? "ok" : "fail"}` });
    node.append(el("div", { class: "head", text: `${run.label}: ${ep.ok ? "success" : ep.outcome}` }));
    node.append(el("div", { class: "reason", text: ep.reason }));
    node.append(el("div", { class: "meta", text: `steps ${ep.steps}${ep.limit ? " / " + ep.limit : ""} · seed ${ep.seed}` }));
    if (ep.gif) node.append(el("img", { class: "gif", src: ep.gif, alt: `rollout of episode ${ep.i}`, loading: "lazy" }));
    else if (ep.gif_missing) node.append(el("p", { class: "missing", text: "GIF recorded but not found in the results folder" }));
    else {
      const n = run.videos_per_task;
      node.append(el("p", { class: "missing", text: `no GIF: this run recorded ${n === undefined || n === null ? "GIFs of the first episodes" : n} per task-level (midas eval --videos N)` }));
    }
    return node;
  }

  function gifList(eps) {
    const with_ = eps.filter((ep) => ep.gif).map((ep) => ep.i);
    return with_.length ? `episodes ${with_.join(", ")} (the others have none)` : "no episode (none in this folder)";
  }

  function visibleRows() {
    return state.rows.filter((row) => row.eps.some((ep) => matches(ep, promptOf(state.key, row.i))));
  }

  function drawMore() {
    const list = panel.querySelector(".cards");
    const rows = visibleRows();
    const upto = Math.min(rows.length, state.shown + data.page_size);
    for (const row of rows.slice(state.shown, upto)) {
      const item = el("div", { class: "episode", "data-index": String(row.i) });
      item.append(el("h4", { text: `episode ${row.i}` }), promptNode(state.key, row.i));
      item.append(el("div", { class: "runs-of-episode" }, ...row.eps.map((ep, k) => card(ep, k))));
      list.append(item);
    }
    state.shown = upto;
    const more = panel.querySelector("button.more");
    more.hidden = upto >= rows.length;
    more.textContent = `show ${Math.min(data.page_size, rows.length - upto)} more`;
  }

  function redraw() {
    const rows = visibleRows();
    const perRun = data.runs.map((run, k) => `${run.label} ${rows.filter((r) => matches(r.eps[k], promptOf(state.key, r.i))).length}`);
    panel.querySelector(".count").textContent =
      `showing ${rows.length} of ${state.rows.length} episodes` + (data.runs.length > 1 ? ` (matching per run: ${perRun.join(", ")})` : "");
    panel.querySelector(".cards").replaceChildren();
    state.shown = 0;
    drawMore();
    const hash = new URLSearchParams({ cell: state.key });
    if (state.failed) hash.set("failed", "1");
    if (state.reason) hash.set("reason", state.reason);
    if (state.dragged) hash.set("dragged", state.dragged);
    history.replaceState(null, "", "#" + hash.toString());
  }

  function select(cls, label, counts, value) {
    const node = el("select", { class: cls });
    node.append(el("option", { value: "", text: label }));
    for (const [name, n] of [...counts.entries()].sort((a, b) => b[1] - a[1])) {
      const opt = el("option", { value: name, text: `${name} (${n})` });
      if (name === value) opt.selected = true;
      node.append(opt);
    }
    return node;
  }

  function open(key, filters) {
    const cell = data.cells[key];
    if (!cell) return;
    Object.assign(state, { key, failed: false, reason: "", dragged: "" }, filters || {});
    state.rows = episodeRows(key);
    document.querySelectorAll("tr.task-row.open").forEach((tr) => tr.classList.remove("open"));
    const tr = document.querySelector(`tr.task-row[data-key="${CSS.escape(key)}"]`);
    if (tr) tr.classList.add("open");
    const reasons = new Map();
    const dragged = new Map();
    for (const row of state.rows) {
      for (const ep of row.eps) if (ep) reasons.set(`${ep.outcome}: ${ep.reason}`, (reasons.get(`${ep.outcome}: ${ep.reason}`) || 0) + 1);
      const p = promptOf(key, row.i);
      for (const d of (p && p.dragged) || []) dragged.set(d, (dragged.get(d) || 0) + 1);
    }
    const rebuilt = Object.keys(data.prompts[key] || {}).length;
    const summary = cell.runs.map((run, k) =>
      el("li", { text: run ? `${data.runs[k].label}: ${run.text}; ` + Object.entries(run.outcomes).map(([o, n]) => `${o} ${n}`).join(", ") +
        (run.status === "ok" ? "" : ` (${run.status}: ${run.reason})`) + `; GIFs of ${gifList(run.episodes)}` : `${data.runs[k].label}: not evaluated` }));
    const failed = el("input", { type: "checkbox", class: "failed-only" });
    failed.checked = state.failed;
    const reason = select("reason", "any outcome and reason", reasons, state.reason);
    const drag = select("dragged", `any dragged object (known for the ${rebuilt} episodes with a rebuilt prompt)`, dragged, state.dragged);
    failed.addEventListener("change", () => { state.failed = failed.checked; redraw(); });
    reason.addEventListener("change", () => { state.reason = reason.value; redraw(); });
    drag.addEventListener("change", () => { state.dragged = drag.value; redraw(); });
    const close = el("button", { class: "close", text: "close" });
    close.addEventListener("click", () => { panel.hidden = true; if (tr) tr.classList.remove("open"); history.replaceState(null, "", "#"); });
    const more = el("button", { class: "more" });
    more.addEventListener("click", drawMore);
    panel.replaceChildren(
      el("h2", { text: cell.title }, " ", close),
      el("ul", { class: "cell-summary" }, ...summary),
      el("div", { class: "filters" }, el("label", {}, failed, " failed only"), " ", reason, " ", drag),
      el("p", { class: "count" }),
      el("div", { class: "cards" }),
      more,
    );
    panel.hidden = false;
    redraw();
    panel.scrollIntoView();
  }

  for (const tr of document.querySelectorAll("tr.task-row")) {
    tr.addEventListener("click", () => open(tr.dataset.key));
    tr.addEventListener("keydown", (ev) => { if (ev.key === "Enter") open(tr.dataset.key); });
  }
  const start = new URLSearchParams(location.hash.slice(1));
  if (start.get("cell")) {
    open(start.get("cell"), { failed: start.get("failed") === "1", reason: start.get("reason") || "", dragged: start.get("dragged") || "" });
  }
})();
