// The siloflux dashboard: the trial list, a trial's M(t) with its steady window and fit, the live
// view of a trial being recorded, and the campaign. Talks only to the read-only API of
// `siloflux serve` (docs/dashboard.md). Plots: uPlot (vendor/, from npm).
/* global uPlot */
import { runningSlope } from "./running.js";
import { withError, twoDigits, count } from "./numbers.js";

const app = document.getElementById("app");
let cleanup = [];
// The current page's plots, for the browser tests (tests/web) and for poking at in the console.
window.siloflux = { plots: {} };  // what the current page must stop when the page changes (streams, timers)

function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}
function fmt(v, digits = 3) {
  if (v === null || v === undefined || Number.isNaN(v)) return "–";
  return typeof v === "number" ? Number(v.toPrecision(digits)).toString() : String(v);
}
async function api(path) {
  const res = await fetch(path);
  const body = await res.json().catch(() => ({ error: `${res.status} ${res.statusText}` }));
  if (!res.ok) throw new Error(body.error || `${res.status}`);
  return body;
}
function showError(e) {
  app.insertAdjacentHTML("afterbegin", `<p class="error">${esc(e.message || e)}</p>`);
}
function statusBadge(s) {
  return `<span class="status status-${esc(s)}">${esc(s)}</span>`;
}
function plotWidth() {
  return Math.max(360, Math.min(1100, app.clientWidth - 40));
}

// ---- trial list ----------------------------------------------------------------------------------

const filterFields = [
  ["grain", "grain", "text"], ["D_min", "D min (mm)", "number"], ["D_max", "D max (mm)", "number"],
  ["ratio_min", "D/d min", "number"], ["ratio_max", "D/d max", "number"], ["since", "since (UTC)", "text"],
];

async function trialList(params) {
  const opts = (list) => list.map((s) => `<option ${params.get("status") === s || params.get("source") === s ? "selected" : ""}>${s}</option>`).join("");
  app.innerHTML = `
    <h1>Trials</h1>
    <form class="filters" id="filters">
      ${filterFields.map(([k, label, type]) => `<label>${label}<input name="${k}" type="${type}" step="any" value="${esc(params.get(k) || "")}"></label>`).join("")}
      <label>status<select name="status"><option value="">any</option>${opts(["recording", "complete", "aborted", "failed", "interrupted"])}</select></label>
      <label>source<select name="source"><option value="">any</option>${opts(["bench", "simulation", "replay", "liggghts", "import"])}</select></label>
      <button>Filter</button>
    </form>
    <div id="list"></div>`;
  document.getElementById("filters").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const q = new URLSearchParams();
    for (const [k, v] of new FormData(ev.target)) if (v !== "") q.set(k, v);
    location.hash = `#/?${q}`;
  });
  const load = async () => {
    const q = new URLSearchParams([...params].filter(([, v]) => v !== ""));
    const trials = await api(`/api/trials?${q}`);
    document.getElementById("list").innerHTML = `
      <table id="trials"><thead><tr><th>id</th><th class="text">status</th><th class="text">source</th>
        <th class="text">created (UTC)</th><th class="text">grain</th><th>d mm</th><th>D mm</th><th>D/d</th>
        <th>fill kg</th><th>samples</th><th>bad lines</th></tr></thead><tbody>
      ${trials.map((t) => `<tr data-id="${t.id}" data-status="${esc(t.status)}">
        <td><a href="#/trial/${t.id}">${t.id}</a></td><td class="text">${statusBadge(t.status)}${t.excluded ? " (excluded)" : ""}</td>
        <td class="text">${esc(t.source)}</td><td class="text">${esc(t.created_utc)}</td><td class="text">${esc(t.grain ?? "–")}</td>
        <td>${fmt(t.d_mm)}</td><td>${fmt(t.D_mm)}</td><td>${fmt(t.ratio)}</td><td>${fmt(t.fill_kg)}</td>
        <td>${t.samples}</td><td>${t.bad_lines}</td></tr>`).join("")}
      </tbody></table><p id="count">${trials.length} trial${trials.length === 1 ? "" : "s"}</p>`;
  };
  await load();
  const timer = setInterval(() => load().catch(() => {}), 5000);  // recording trials change
  cleanup.push(() => clearInterval(timer));
}

// ---- one trial -----------------------------------------------------------------------------------

// The window [t0, t1] without its gaps (the stops left out of the fit): the shaded spans.
function windowSpans(window, gaps) {
  let spans = [[window[0], window[1]]];
  for (const [a, b] of gaps || []) {
    spans = spans.flatMap(([s, e]) => (b <= s || a >= e ? [[s, e]] : [[s, Math.max(s, a)], [Math.min(e, b), e]]))
      .filter(([s, e]) => e > s);
  }
  return spans;
}

// Under an M(t) plot: the reading under the cursor, and how to zoom (uPlot's own: drag across
// the plot to zoom into that time, double-click to see it all again).
function readoutLine(name) {
  return `<p class="readout"><span id="readout-${name}">t = – s, M = – g</span> · drag across the plot to zoom in, double-click to zoom out</p>`;
}
function readoutHook(name) {
  return (u) => {
    const i = u.cursor.idx;
    const el = document.getElementById(`readout-${name}`);
    if (!el) return;
    const t = i === null || i === undefined ? null : u.data[0][i], m = t === null ? null : u.data[1][i];
    el.textContent = t === null || m === null || m === undefined ? "t = – s, M = – g" : `t = ${t.toFixed(2)} s, M = ${m.toFixed(2)} g`;
  };
}

// A uPlot hook that shades the window (a stop in it left as a gap), draws vertical marks at
// event times, and writes the cursor's reading into readout-NAME.
function overlay(window, marks, gaps, name) {
  return {
    hooks: {
      setCursor: [readoutHook(name)],
      drawClear: [(u) => {
        if (!window) return;
        const ctx = u.ctx;
        ctx.save();
        ctx.fillStyle = "rgba(255, 200, 40, 0.18)";
        for (const [s, e] of windowSpans(window, gaps)) {
          const x0 = u.valToPos(s, "x", true), x1 = u.valToPos(e, "x", true);
          ctx.fillRect(x0, u.bbox.top, x1 - x0, u.bbox.height);
        }
        ctx.restore();
      }],
      draw: [(u) => {
        const ctx = u.ctx;
        ctx.save();
        for (const m of marks) {
          const x = u.valToPos(m.t, "x", true);
          ctx.strokeStyle = m.color;
          ctx.setLineDash([4, 4]);
          ctx.beginPath();
          ctx.moveTo(x, u.bbox.top);
          ctx.lineTo(x, u.bbox.top + u.bbox.height);
          ctx.stroke();
        }
        ctx.restore();
      }],
    },
  };
}

const eventColors = { clog: "#c0392b", flow_resumed: "#27ae60", disconnect: "#8e44ad", reconnect: "#2980b9", aperture_opened: "#e67e22",
  overload: "#d35400", overload_ended: "#16a085", underload: "#d35400", underload_ended: "#16a085" };

// The pictures stored with the trial (a simulated run's slices through the axis), in the order
// they were stored, each linked to its full-size PNG.
function pictures(list) {
  if (!list || !list.length) return "";
  return `<h2>Pictures of the grains</h2><div id="pictures" class="pictures">
    ${list.map((p) => `<figure data-name="${esc(p.name)}"><a href="${esc(p.url)}" target="_blank" rel="noopener"><img src="${esc(p.url)}" alt="${esc(p.caption)}" width="${p.width_px}" height="${p.height_px}"></a>
      <figcaption>${esc(p.caption)}</figcaption></figure>`).join("")}</div>`;
}

async function trialPage(id) {
  const [t, s] = await Promise.all([api(`/api/trials/${id}`), api(`/api/trials/${id}/samples?max=6000`)]);
  if (t.status === "recording") return livePage(t, s);
  const a = t.analysis || {};
  const w = a.ok ? [a.window.t0_s, a.window.t1_s] : null;
  app.innerHTML = `
    <h1>Trial ${t.id} ${statusBadge(t.status)}</h1>
    <dl class="facts">
      <dt>grain</dt><dd>${esc(t.grain ?? "–")} (d = ${fmt(t.d_mm)} mm)</dd>
      <dt>aperture</dt><dd>${esc(t.aperture ?? "–")} (D = ${fmt(t.D_mm)} mm, D/d = ${fmt(t.ratio)})</dd>
      <dt>source</dt><dd>${esc(t.source)}, created ${esc(t.created_utc)}</dd>
      <dt>samples</dt><dd>${s.total}${s.every > 1 ? ` (one in ${s.every} plotted)` : ""}, ${count(t.bad_lines, "bad line")}</dd>
      <dt>flux</dt><dd id="q-value">${a.ok ? `Q = ${withError(a.Q_kg_s, a.Q_se_kg_s)} kg/s (95 %: ± ${twoDigits(a.Q_ci95_kg_s)}, ν = ${fmt(a.dof, 2)}; ${esc(a.classification)}; R² = ${fmt(a.r2, 6)}; ${esc(a.se_method)})` : `no flux: ${esc(a.message)}`}</dd>
      ${a.ok && (a.flags || []).length ? `<dt>caution</dt><dd id="q-flags" class="warn">${(a.flags || []).map(esc).join(", ")}: ${esc(a.message)}</dd>` : ""}
      <dt>window</dt><dd id="window-info">${a.ok ? `${esc(a.window.rule)} rule, t = ${fmt(w[0], 4)} … ${fmt(w[1], 4)} s, M − M<sub>open</sub> = ${fmt(a.window.m0_kg)} … ${fmt(a.window.m1_kg)} kg; opening at ${fmt(a.opening.t_s, 4)} s (${a.opening.marked ? "operator's mark" : "detected"})` : "–"}</dd>
    </dl>
    <div class="plots"><div><div id="plot-mass" ${w ? `data-t0="${w[0]}" data-t1="${w[1]}"` : ""}></div>${readoutLine("mass")}</div><div id="plot-resid"></div></div>
    ${pictures(t.pictures)}
    <h2>Events</h2>
    <table id="events"><thead><tr><th>t (s)</th><th class="text">event</th><th class="text">note</th></tr></thead><tbody>
      ${(t.events || []).map((e) => `<tr><td>${fmt(e.t_s, 5)}</td><td class="text">${esc(e.kind)}</td><td class="text">${esc(e.note)}</td></tr>`).join("")}
      ${(a.clogs || []).map((c) => `<tr><td>${fmt(c.t_s, 5)}</td><td class="text">clog (analysis)</td><td class="text">${fmt(c.duration_s)} s</td></tr>`).join("")}
    </tbody></table>`;
  // M(t) and the fitted line over the window.
  // The analysis's line over each flowing segment of the window (a stop in it is a gap).
  const segs = t.fit ? (t.fit.segments || [{ t_s: t.fit.t_s, intercept_kg: t.fit.intercept_kg }]) : [];
  const fitY = s.t_s.map((x) => {
    const g = segs.find((sg) => x >= sg.t_s[0] && x <= sg.t_s[1]);
    return g ? (g.intercept_kg + t.fit.slope_kg_s * x) * 1000 : null;
  });
  const marks = [...(t.events || []).filter((e) => e.t_s !== null && eventColors[e.kind]).map((e) => ({ t: e.t_s, color: eventColors[e.kind] })),
    ...(a.clogs || []).map((c) => ({ t: c.t_s, color: eventColors.clog }))];
  const massPlot = new uPlot({
    title: "M(t)", width: plotWidth(), height: 360, ...overlay(w, marks, a.ok ? a.window.gaps : [], "mass"),
    scales: { x: { time: false } },
    axes: [{ label: "t (s)" }, { label: "M (g)", size: 70 }],
    series: [{ label: "t (s)" }, { label: "mass (g)", stroke: "#1f77b4", width: 1.5 }, { label: "fit (g)", stroke: "#d62728", width: 2, dash: [6, 4] }],
  }, [s.t_s, s.m_g, fitY], document.getElementById("plot-mass"));
  window.siloflux.plots.mass = massPlot;
  cleanup.push(() => massPlot.destroy());
  if (t.fit) {
    const r = t.fit.residuals;
    const resid = new uPlot({
      title: "residuals over the window", width: Math.min(plotWidth(), 700), height: 260,
      scales: { x: { time: false } }, axes: [{ label: "t (s)" }, { label: "M − fit (g)", size: 60 }],
      series: [{ label: "t (s)" }, { label: "residual (g)", stroke: "#555", width: 1, points: { show: false } }],
    }, [r.t_s, r.r_g], document.getElementById("plot-resid"));
    cleanup.push(() => resid.destroy());
  }
}

function livePage(t, s) {
  app.innerHTML = `
    <h1>Trial ${t.id} <span id="trial-status">${statusBadge(t.status)}</span> <span id="live-state">live</span></h1>
    <p>${esc(t.grain ?? "")} ${t.D_mm ? `through D = ${fmt(t.D_mm)} mm` : ""} · ${esc(t.source)}</p>
    <div class="live">
      <div>mass<b id="live-mass">–</b></div>
      <div>running Q (last 5 s)<b id="live-q">–</b></div>
      <div>rate<b id="live-rate">–</b></div>
      <div>samples<b id="live-count">0</b></div>
      <div>bad lines<b id="live-bad">${t.bad_lines}</b></div>
      <div>balance<b id="live-load">–</b></div>
      <div>elapsed<b id="live-elapsed">–</b></div>
    </div>
    <div id="plot-live"></div>${readoutLine("live")}`;
  const ts = [...s.t_s], ms = [...s.m_g];
  const plot = new uPlot({
    title: "M(t), live", width: plotWidth(), height: 360, scales: { x: { time: false } },
    ...overlay(null, [], [], "live"),
    axes: [{ label: "t (s)" }, { label: "M (g)", size: 70 }],
    series: [{ label: "t (s)" }, { label: "mass (g)", stroke: "#1f77b4", width: 1.5 }],
  }, [ts, ms], document.getElementById("plot-live"));
  window.siloflux.plots.live = plot;
  let dirty = true;
  const update = () => {
    if (!dirty) return;
    dirty = false;
    plot.setData([ts, ms]);
    const q = ts.length ? runningSlope(ts, ms, 5) : null;
    const recent = ts.filter((x) => x >= ts[ts.length - 1] - 5).length;
    document.getElementById("live-mass").textContent = ms.length ? `${ms[ms.length - 1].toFixed(2)} g` : "–";
    document.getElementById("live-q").textContent = q === null ? "–" : `${(q / 1000).toFixed(5)} kg/s`;
    document.getElementById("live-rate").textContent = ts.length > 1 ? `${(recent / Math.min(5, ts[ts.length - 1] - ts[0] || 5)).toFixed(1)} Hz` : "–";
    document.getElementById("live-count").textContent = String(ts.length);
    document.getElementById("live-elapsed").textContent = ts.length ? `${ts[ts.length - 1].toFixed(1)} s` : "–";
  };
  // The stream goes on after the last sample the samples call gave; a decimated start is
  // dropped and the stream sends every sample from the first.
  let last = s.last_seq ?? -1;
  if (s.every !== 1) { ts.length = 0; ms.length = 0; last = -1; }
  // The stream; after a network hiccup it is opened again after the last sample received.
  let src = null, ended = false, retry = null;
  const open = () => {
    src = new EventSource(`/api/trials/${t.id}/live${last >= 0 ? `?after=${last}` : ""}`);
    src.addEventListener("samples", (ev) => {
      const d = JSON.parse(ev.data);
      for (let i = 0; i < d.seq.length; ++i) { ts.push(d.t_s[i]); ms.push(d.m_g[i]); }
      if (d.seq.length) last = d.seq[d.seq.length - 1];
      dirty = true;
    });
    src.addEventListener("status", (ev) => {
      const d = JSON.parse(ev.data);
      document.getElementById("live-bad").textContent = String(d.bad_lines);
      // The balance's own word that it has no reading (its overload or underload lines).
      const load = document.getElementById("live-load");
      load.textContent = d.load_state === "overload" ? "OVERLOAD: over its capacity, no readings"
        : d.load_state === "underload" ? "UNDERLOAD: pan lifted or below zero, no readings" : "reading";
      load.className = d.load_state ? "alarm" : "";
    });
    src.addEventListener("end", (ev) => {
      const d = JSON.parse(ev.data);
      ended = true;
      src.close();
      dirty = true;
      update();
      // The badge says what the trial is now; the line, that the recording is over.
      document.getElementById("trial-status").innerHTML = statusBadge(d.status);
      document.getElementById("live-state").innerHTML = `recording ended · <a href="#/trial/${t.id}" id="reload">show the analysis</a>`;
      document.getElementById("reload").addEventListener("click", (e) => { e.preventDefault(); route(); });
    });
    src.onerror = () => {
      src.close();
      if (!ended) {
        document.getElementById("live-state").textContent = "reconnecting…";
        retry = setTimeout(() => { document.getElementById("live-state").textContent = "live"; open(); }, 1000);
      }
    };
  };
  open();
  const timer = setInterval(update, 250);
  update();
  cleanup.push(() => { ended = true; src.close(); clearTimeout(retry); clearInterval(timer); plot.destroy(); });
}

// ---- campaign ------------------------------------------------------------------------------------

// uPlot shares one x array between series: merge them, null where a series has no point.
function merged(seriesList) {
  const xs = [...new Set(seriesList.flatMap((s) => s.x))].sort((a, b) => a - b);
  const index = new Map(xs.map((x, i) => [x, i]));
  const ys = seriesList.map((s) => {
    const y = new Array(xs.length).fill(null);
    s.x.forEach((x, i) => { y[index.get(x)] = s.y[i]; });
    return y;
  });
  return [xs, ...ys];
}

const palette = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf"];

async function campaignPage(params) {
  const c = await api(`/api/campaign?${params}`);
  // φ_ff to give by hand: needed when the campaign cannot estimate it, a choice otherwise.
  const phiForm = `<form class="filters" id="phi-ff-form"><label>φ<sub>ff</sub> (empty: estimated)<input name="phi_ff" type="number" step="any" min="0.2" max="0.74" placeholder="0.56" value="${esc(params.get("phi_ff") || "")}"></label><button>Analyse</button></form>`;
  const wireForm = () => document.getElementById("phi-ff-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const q = new URLSearchParams(params);
    const v = new FormData(ev.target).get("phi_ff");
    if (v) q.set("phi_ff", v); else q.delete("phi_ff");
    location.hash = `#/campaign?${q}`;
  });
  if (!c.ok) {
    app.innerHTML = `<h1>Campaign</h1><p id="campaign-message">${esc(c.message)}</p>${c.needs_phi_ff ? phiForm : ""}`;
    if (c.needs_phi_ff) wireForm();
    return;
  }
  const pf = c.phi_ff;
  app.innerHTML = `
    <h1>Campaign</h1>
    <p id="phi-ff">φ<sub>ff</sub> = ${withError(pf.value, pf.se)} (${esc(pf.method)}); ${count(c.trials_used, "trial")} in ${count(c.groups.length, "group")}</p>
    ${phiForm}
    ${c.taken_flagged || c.taken_ended ? `<p id="campaign-flags" class="warn">${c.taken_flagged ? `${c.taken_flagged} of the trials taken have an interval with a flag (few degrees of freedom or a correlation at its limit)` : ""}${c.taken_flagged && c.taken_ended ? "; " : ""}${c.taken_ended ? `${c.taken_ended} taken whose flow ended with no fill known (the window closed before the end)` : ""}</p>` : ""}
    <div class="plots"><div id="plot-q"></div><div id="plot-f"></div></div>
    <h2>Groups</h2>
    <table id="groups"><thead><tr><th class="text">grain</th><th>d mm</th><th>D mm</th><th>D/d</th><th>n</th>
      <th>Q kg/s ± se</th><th>Q<sub>ff</sub> kg/s</th><th>F ± se</th><th>⟨φ⟩<sub>A</sub> ± se</th></tr></thead><tbody>
      ${c.groups.map((g) => `<tr><td class="text">${esc(g.grain)}</td><td>${fmt(g.d_mm)}</td><td>${fmt(g.D_mm)}</td><td>${fmt(g.ratio)}</td>
        <td>${g.n}</td><td>${withError(g.Q_mean_kg_s, g.Q_se_kg_s)}</td><td>${fmt(g.Q_ff_kg_s, 4)}</td>
        <td>${withError(g.F, g.F_se)}</td><td>${withError(g.phi_A, g.phi_A_se)}</td></tr>`).join("")}
    </tbody></table>
    <h2>Laws fitted to F(D/d)</h2>
    <table id="laws"><thead><tr><th class="text">law</th><th class="text">parameters</th><th>RMSE</th></tr></thead><tbody>
      ${c.laws.map((l) => `<tr><td class="text">${esc(l.law)}</td><td class="text">${l.ok ? Object.entries(l.params).map(([k, p]) => `${esc(k)} = ${withError(p.value, p.se)}`).join(", ") : `not fitted: ${esc(l.message)}`}</td><td>${l.ok ? fmt(l.rmse_F) : "–"}</td></tr>`).join("")}
    </tbody></table>`;
  wireForm();
  const grains = [...new Set(c.groups.map((g) => g.grain))];
  const points = { show: true, size: 7 };
  const noLine = () => null;
  const byGrain = (fx, fy) => grains.map((gr) => {
    const gs = c.groups.filter((g) => g.grain === gr);
    return { x: gs.map(fx), y: gs.map(fy) };
  });
  const q = new uPlot({
    title: "Q vs D", width: Math.min(plotWidth(), 560), height: 360,
    scales: { x: { time: false, distr: 3 }, y: { distr: 3 } },
    axes: [{ label: "D (mm)" }, { label: "Q (kg/s)", size: 80 }],
    series: [{ label: "D (mm)" }, ...grains.map((g, i) => ({ label: g, stroke: palette[i % palette.length], paths: noLine, points }))],
  }, merged(byGrain((g) => g.D_mm, (g) => g.Q_mean_kg_s)), document.getElementById("plot-q"));
  const curves = c.curves.map((cv) => ({ x: cv.ratio, y: cv.F }));
  const f = new uPlot({
    title: "F = Q/Q_ff vs D/d", width: Math.min(plotWidth(), 560), height: 360,
    scales: { x: { time: false, distr: 3 } },
    axes: [{ label: "D/d" }, { label: "F", size: 50 }],
    series: [{ label: "D/d" },
      ...grains.map((g, i) => ({ label: g, stroke: palette[i % palette.length], paths: noLine, points })),
      ...c.curves.map((cv, i) => ({ label: cv.law, stroke: palette[(i + grains.length) % palette.length], width: 1.5, spanGaps: true, points: { show: false } }))],
  }, merged([...byGrain((g) => g.ratio, (g) => g.F), ...curves]), document.getElementById("plot-f"));
  cleanup.push(() => { q.destroy(); f.destroy(); });
}

// ---- routing -------------------------------------------------------------------------------------

async function route() {
  for (const f of cleanup) f();
  cleanup = [];
  window.siloflux.plots = {};
  const [path, query] = location.hash.replace(/^#/, "").split("?");
  const params = new URLSearchParams(query || "");
  app.innerHTML = "<p>Loading…</p>";
  try {
    const m = path.match(/^\/trial\/(\d+)$/);
    if (m) await trialPage(m[1]);
    else if (path === "/campaign") await campaignPage(params);
    else await trialList(params);
  } catch (e) {
    showError(e);
  }
}

window.addEventListener("hashchange", route);
api("/api/status").then((s) => { document.getElementById("db-name").textContent = `${s.db} (read-only)`; }).catch(() => {});
route();
