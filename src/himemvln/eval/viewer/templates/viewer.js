// himemvln episode viewer: an episode list and an episode page with a step slider.
// Data arrive as scripts (data/index.js, data/episode_NNNN.js) so the page works from file://.
"use strict";

const HIMEM = (() => {
  const state = { index: null, episodes: {}, sortKey: null, sortDir: 1, filter: "" };
  const NUM_VIEWS = 12;
  const TILE = 64; // px a view tile is shown at (the recorded size may differ)

  const el = (tag, attrs = {}, ...children) => {
    const node = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs)) {
      if (k === "class") node.className = v;
      else if (k === "text") node.textContent = v;
      else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
      else node.setAttribute(k, v);
    }
    for (const c of children) node.append(c);
    return node;
  };
  const pct = (v) => (v === null || v === undefined || Number.isNaN(v) ? "-" : (100 * v).toFixed(1));
  const num = (v, d = 2) => (v === null || v === undefined || Number.isNaN(v) ? "-" : Number(v).toFixed(d));
  const app = () => document.getElementById("app");

  // ---- routing ----------------------------------------------------------------------------
  function route() {
    const m = /^#episode=(.+)$/.exec(location.hash);
    if (m) showEpisode(decodeURIComponent(m[1]));
    else showIndex();
  }

  function index(data) {
    state.index = data;
    document.getElementById("run-title").textContent =
      `${data.run.split} — ${data.run.config.navigator.kind} navigator — ${data.episodes.length} episodes`;
    window.addEventListener("hashchange", route);
    route();
  }

  // ---- the episode list ---------------------------------------------------------------------
  const COLUMNS = [
    ["id", "episode", (e) => e.id, (e) => e.id, "text"],
    ["ended", "ended by", (e) => e.ended, (e) => e.ended, "text ended"],
    ["SR", "SR", (e) => e.metrics.SR, (e) => num(e.metrics.SR, 0)],
    ["NE", "NE (m)", (e) => e.metrics.NE, (e) => num(e.metrics.NE)],
    ["SPL", "SPL %", (e) => e.metrics.SPL, (e) => pct(e.metrics.SPL)],
    ["nDTW", "nDTW %", (e) => e.metrics.nDTW, (e) => pct(e.metrics.nDTW)],
    ["SDTW", "SDTW %", (e) => e.metrics.SDTW, (e) => pct(e.metrics.SDTW)],
    ["OSR", "OSR", (e) => e.metrics.OSR, (e) => num(e.metrics.OSR, 0)],
    ["TL", "TL (m)", (e) => e.metrics.TL, (e) => num(e.metrics.TL)],
    ["steps", "steps", (e) => e.metrics.steps, (e) => num(e.metrics.steps, 0)],
    ["revisit", "revisit %", (e) => e.amnesia.revisit_rate, (e) => pct(e.amnesia.revisit_rate)],
    ["loops", "loops", (e) => e.amnesia.loop_count, (e) => num(e.amnesia.loop_count, 0)],
    ["reversal", "reversal %", (e) => e.amnesia.reversal_rate, (e) => pct(e.amnesia.reversal_rate)],
    ["instruction", "instruction", (e) => e.instruction, (e) => e.instruction, "text"],
  ];

  function showIndex() {
    const root = app();
    root.replaceChildren();
    const filter = el("input", { type: "text", id: "filter", placeholder: "filter: id, ended by, instruction words" });
    filter.value = state.filter;
    filter.addEventListener("input", () => { state.filter = filter.value; renderRows(); });
    root.append(el("div", { class: "controls" }, filter, el("span", { id: "shown", class: "note" })));
    const head = el("tr");
    for (const [key, label, , , cls] of COLUMNS) {
      head.append(el("th", { class: cls || "", "data-key": key, text: label,
        onclick: () => { state.sortDir = state.sortKey === key ? -state.sortDir : 1; state.sortKey = key; renderRows(); } }));
    }
    root.append(el("table", { id: "episode-list" }, el("thead", {}, head), el("tbody")));
    renderRows();
  }

  function renderRows() {
    const words = state.filter.toLowerCase().split(/\s+/).filter(Boolean);
    let rows = state.index.episodes.filter((e) => {
      const hay = `${e.id} ${e.ended} ${e.instruction}`.toLowerCase();
      return words.every((w) => hay.includes(w));
    });
    if (state.sortKey) {
      const get = COLUMNS.find((c) => c[0] === state.sortKey)[2];
      rows = rows.slice().sort((a, b) => {
        const x = get(a), y = get(b);
        if (x === y) return 0;
        if (x === null || x === undefined) return 1;
        if (y === null || y === undefined) return -1;
        return (x < y ? -1 : 1) * state.sortDir;
      });
    }
    const body = document.querySelector("#episode-list tbody");
    body.replaceChildren();
    for (const e of rows) {
      const tr = el("tr", { class: `ended-${e.ended.split(" ")[0]}`, "data-episode": e.id });
      for (const [key, , , show, cls] of COLUMNS) {
        const td = el("td", { class: cls || "" });
        if (key === "id") td.append(el("a", { href: `#episode=${encodeURIComponent(e.id)}`, text: e.id }));
        else td.textContent = show(e);
        tr.append(td);
      }
      body.append(tr);
    }
    document.getElementById("shown").textContent = ` ${rows.length} of ${state.index.episodes.length} episodes`;
  }

  // ---- one episode --------------------------------------------------------------------------
  function showEpisode(id) {
    const entry = state.index.episodes.find((e) => e.id === id);
    if (!entry) { app().replaceChildren(el("p", { text: `No episode ${id} in this run.` })); return; }
    if (state.episodes[entry.slug]) { renderEpisode(state.episodes[entry.slug]); return; }
    app().replaceChildren(el("p", { text: "Loading…" }));
    const script = el("script", { src: `data/${entry.slug}.js` });
    script.onerror = () => app().replaceChildren(el("p", { text: `data/${entry.slug}.js is missing` }));
    document.body.append(script);
  }

  function episode(data) {
    state.episodes[data.slug] = data;
    const m = /^#episode=(.+)$/.exec(location.hash);
    if (m && decodeURIComponent(m[1]) === data.id) renderEpisode(data);
  }

  function renderEpisode(ep) {
    const root = app();
    root.replaceChildren();
    const m = ep.metrics;
    root.append(el("h2", { text: `Episode ${ep.id} — ended by ${ep.ended}` }));
    root.append(el("p", { class: "instruction", text: ep.instruction }));
    root.append(el("p", { class: "note", text:
      `SR ${num(m.SR, 0)} · NE ${num(m.NE)} m · SPL ${pct(m.SPL)} % · nDTW ${pct(m.nDTW)} % · ` +
      `SDTW ${pct(m.SDTW)} % · TL ${num(m.TL)} m · revisit ${pct(ep.amnesia.revisit_rate)} % · ` +
      `loops ${num(ep.amnesia.loop_count, 0)} · reversal ${pct(ep.amnesia.reversal_rate)} %` }));
    if (ep.error) root.append(el("pre", { class: "status-error", text: ep.traceback || ep.error }));
    if (ep.video) root.append(el("p", {}, el("a", { href: ep.video, text: "video (MP4)" })));
    const map = el("div", { class: "map", id: "map" },
      el("img", { src: ep.map.image, width: ep.map.width, height: ep.map.height, alt: "top-down map" }));
    const svg = document.createElementNS("http://www.w3.org/2000/svg", "svg");
    svg.setAttribute("width", ep.map.width);
    svg.setAttribute("height", ep.map.height);
    svg.id = "map-overlay";
    map.append(svg);
    const panel = el("div", { class: "panel", id: "step-panel" });
    const last = Math.max(ep.steps.length - 1, 0);
    const slider = el("input", { type: "range", id: "step-slider", min: 0, max: last, value: 0 });
    const label = el("span", { id: "step-number" });
    slider.addEventListener("input", () => renderStep(ep, Number(slider.value)));
    root.append(el("div", { class: "controls" }, el("label", { text: "decision step " }), slider, label));
    root.append(el("div", { class: "layout" }, map, panel));
    renderStep(ep, 0);
  }

  function toPx(frame, x, z) { return [frame.x0_px + frame.sx * x, frame.z0_px + frame.sz * z]; }

  function svgEl(tag, attrs) {
    const node = document.createElementNS("http://www.w3.org/2000/svg", tag);
    for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
    return node;
  }

  function drawOverlay(ep, k) {
    // the memory graph as it stood at step k, and where the agent was
    const svg = document.getElementById("map-overlay");
    svg.replaceChildren();
    const f = ep.map;
    const locs = ep.localizations.filter((l) => l.step <= k);
    const nodes = ((ep.graph && ep.graph.nodes) || []).filter((n) => n.position && n.created_step <= k);
    const byId = Object.fromEntries(nodes.map((n) => [n.id, n]));
    const visits = {};
    for (const l of locs) visits[l.node] = (visits[l.node] || 0) + 1;
    for (let i = 1; i < locs.length; i++) {
      const a = byId[locs[i - 1].node], b = byId[locs[i].node];
      if (!a || !b || a === b) continue;
      const [x1, y1] = toPx(f, a.position[0], a.position[2]);
      const [x2, y2] = toPx(f, b.position[0], b.position[2]);
      svg.append(svgEl("line", { x1, y1, x2, y2, stroke: "#9467bd", "stroke-width": 1.5, "stroke-dasharray": "3 2" }));
    }
    const current = locs.length ? locs[locs.length - 1].node : null;
    for (const n of nodes) {
      const [cx, cy] = toPx(f, n.position[0], n.position[2]);
      svg.append(svgEl("circle", { cx, cy, r: 4 + 2 * ((visits[n.id] || 1) - 1), fill: n.id === current ? "#9467bd" : "none",
        stroke: "#9467bd", "stroke-width": 1.5, class: "graph-node" }));
    }
    const step = ep.steps[k];
    if (step && step.pose) {
      const [x, y] = toPx(f, step.pose.position[0], step.pose.position[2]);
      const h = step.pose.heading; // CCW from -z; on the page -z is up
      const x2 = x + 14 * Math.sign(f.sx) * -Math.sin(h), y2 = y + 14 * Math.sign(f.sz) * -Math.cos(h);
      svg.append(svgEl("line", { x1: x, y1: y, x2, y2, stroke: "#d62728", "stroke-width": 3 }));
      svg.append(svgEl("circle", { cx: x, cy: y, r: 6, fill: "#d62728", stroke: "#fff", "stroke-width": 2, id: "agent-marker" }));
    }
  }

  function stripOf(step) {
    // views left to right from behind-left round to behind-right: view k looks k*30° LEFT
    const strip = el("div", { class: "strip", id: "view-strip" });
    if (!step.view_strip) {
      strip.append(el("p", { class: "note", text: "no view images recorded (run.step_images=0, or a run from before they were recorded)" }));
      return strip;
    }
    for (let i = 0; i < NUM_VIEWS; i++) {
      const view = (6 - i + NUM_VIEWS) % NUM_VIEWS;
      const tile = el("div", { class: "tile", title: `view ${view} (${view * 30}° left)` }, el("span", { text: `${view * 30}°` }));
      tile.style.width = `${TILE}px`;
      tile.style.height = `${TILE}px`;
      tile.style.backgroundImage = `url("${step.view_strip}")`;
      tile.style.backgroundSize = `${TILE * NUM_VIEWS}px ${TILE}px`;
      tile.style.backgroundPosition = `${-view * TILE}px 0`;
      strip.append(tile);
    }
    for (const c of step.candidates) {
      const deg = (c.angle * 180) / Math.PI;
      const pos = ((((6.5 - deg / 30) % NUM_VIEWS) + NUM_VIEWS) % NUM_VIEWS) * TILE;
      const mark = el("div", { class: `cand${c.id === step.choice ? " chosen" : ""}`, text: String(c.id),
        title: `candidate ${c.id}: ${deg.toFixed(0)}° left, ${num(c.distance)} m` });
      mark.style.left = `${pos}px`;
      strip.append(mark);
    }
    return strip;
  }

  function turnWords(rad) {
    // angles are counter-clockwise (left) in [0, 2π); past 180° left is a turn right
    const deg = ((((rad * 180) / Math.PI) % 360) + 360) % 360;
    return deg > 180 ? `${(360 - deg).toFixed(0)}° right` : `${deg.toFixed(0)}° left`;
  }

  function actionText(step) {
    const a = step.action || {};
    if (a.type === "stop") return "STOP";
    if (a.type === "move_to") {
      const back = a.distance === 0 ? " (turn only)" : "";
      return `move to candidate ${step.choice} — turn ${turnWords(a.angle)}, ${num(a.distance)} m${back}`;
    }
    return "-";
  }

  function renderStep(ep, k) {
    document.getElementById("step-number").textContent = ` ${k + 1} of ${ep.steps.length}`;
    drawOverlay(ep, k);
    const panel = document.getElementById("step-panel");
    panel.replaceChildren();
    const step = ep.steps[k];
    if (!step) { panel.append(el("p", { text: "This episode has no decision step." })); return; }
    panel.setAttribute("data-step", String(step.step));
    panel.append(el("h3", { id: "step-title", text: `Step ${step.step}: ${actionText(step)}` }));
    panel.append(stripOf(step));
    panel.append(el("p", { class: "note", text: "Each tile is one view (its centre direction below it); a marker sits at its candidate's angle, the chosen one in red." }));
    const head = el("tr", {}, ...["id", "angle (° left)", "distance (m)", "novelty", "priority", "back", "description"].map((t) => el("th", { text: t })));
    const table = el("table", { id: "candidates" }, head);
    for (const c of step.candidates) {
      table.append(el("tr", { class: c.id === step.choice ? "chosen" : "" },
        el("td", { text: String(c.id) }), el("td", { text: ((c.angle * 180) / Math.PI).toFixed(0) }),
        el("td", { text: num(c.distance) }), el("td", { text: num(c.novelty) }), el("td", { text: num(c.priority) }),
        el("td", { text: c.points_back ? "yes" : "" }), el("td", { class: "text", text: c.text })));
    }
    panel.append(table);
    const status = step.parse_status || "-";
    panel.append(el("p", {}, "parse status: ", el("span", { class: `status-${status}`, id: "parse-status", text: status }),
      step.fallback_reason ? ` (${step.fallback_reason})` : "", step.llm_error ? ` — ${step.llm_error}` : ""));
    if (step.reasoning && step.reasoning.thought) panel.append(el("p", { class: "note", text: `thought: ${step.reasoning.thought}` }));
    const loc = step.localization;
    if (loc) panel.append(el("p", { class: "note", text: `Localer: place ${loc.node}${loc.is_revisit ? " (revisit)" : ""}, similarity ${num(loc.similarity)}, threshold ${num(loc.threshold)}, ${loc.num_nodes} places` }));
    panel.append(el("h3", { text: "Localer" }), el("pre", { text: step.localer_text || "(Localer off)" }));
    panel.append(el("h3", { text: "Globaler" }), el("pre", { text: step.globaler_text || "(Globaler off)" }));
    if (step.messages.length) {
      const prompt = step.messages.map((msg) => `--- ${msg.role} ---\n${typeof msg.content === "string" ? msg.content : JSON.stringify(msg.content, null, 1)}`).join("\n");
      panel.append(el("h3", { text: "Prompt" }), el("pre", { id: "prompt", text: prompt }));
      panel.append(el("h3", { text: "Raw answer" }), el("pre", { id: "raw-answer", text: step.raw_output || "(empty)" }));
      if (step.repair_output) panel.append(el("h3", { text: "Repair answer" }), el("pre", { text: step.repair_output }));
    }
  }

  return { index, episode };
})();
