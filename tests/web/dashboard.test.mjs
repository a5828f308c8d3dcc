// The dashboard in a real browser: Debian's headless Chromium driven by playwright-core against
// `siloflux serve` on a test database. The list loads (and filters), a trial's plot shows its
// steady window, the campaign page shows its groups and phi_ff, and a live trial's plot grows
// while a simulated balance records.
//   node tests/web/dashboard.test.mjs BIN [SCREENSHOT_DIR]
import assert from "node:assert/strict";
import { spawn, execFileSync } from "node:child_process";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";
import { createRequire } from "node:module";
import { fileURLToPath } from "node:url";

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "../..");
const { chromium } = createRequire(path.join(root, "web/package.json"))("playwright-core");
const bin = path.resolve(process.argv[2] || path.join(root, "build/bin/siloflux"));
const shots = process.argv[3];
const dir = fs.mkdtempSync(path.join(os.tmpdir(), "siloflux-web-"));
const db = path.join(dir, "t.db");
const children = [];
let browser;

function sf(...args) {
  return execFileSync(bin, [...args, "--db", db], { encoding: "utf8" });
}
function background(args) {
  const p = spawn(bin, args, { stdio: ["ignore", "pipe", "pipe"] });
  children.push(p);
  let err = "";
  p.stderr.on("data", (d) => { err += d; });
  const firstLine = new Promise((resolve, reject) => {
    let out = "";
    p.stdout.on("data", (d) => {
      out += d;
      const nl = out.indexOf("\n");
      if (nl >= 0) resolve(out.slice(0, nl));
    });
    p.on("exit", (code) => reject(new Error(`${args[0]} exited (${code}) before printing: ${err}`)));
  });
  return { p, firstLine, stderr: () => err };
}
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
let checks = 0;
function ok(cond, what) {
  assert.ok(cond, what);
  ++checks;
  console.log(`ok ${checks} - ${what}`);
}

// Ten imported trials of glass-1.15: five apertures x two repeats, a linear discharge each at the
// flux of F = 1 - exp(-D/13d) with phi_ff = 0.54 (the campaign page then has five groups).
function makeDatabase() {
  sf("catalog", "load-paper");
  let seed = 7;
  const noise = () => { seed = (seed * 1103515245 + 12345) % 2147483648; return (seed / 2147483648 - 0.5) * 0.1; };
  for (const D of ["5.0", "8.0", "11.9", "16.0", "20.0"].map(Number)) {
    const d = 1.15, rho = 2540, A = Math.PI * (D / 1000) ** 2 / 4;
    const Q = 0.54 * A * rho * Math.sqrt(9.81 * D / 1000) * (1 - Math.exp(-D / (13 * d)));
    for (let rep = 0; rep < 2; ++rep) {
      const rows = ["t_s,mass_g"];
      for (let i = 0; i < 600; ++i) {
        const t = i / 10;
        const m = t < 2 ? 0 : Math.min(Q * (t - 2) * 1000, 2500);
        rows.push(`${t.toFixed(2)},${(m + noise()).toFixed(2)}`);
      }
      const f = path.join(dir, `D${D}_${rep}.csv`);
      fs.writeFileSync(f, rows.join("\n") + "\n");
      sf("import", f, "--grain", "glass-1.15", "--aperture", `D${D.toFixed(1)}`);
    }
  }
}

async function main() {
  makeDatabase();
  const server = background(["serve", "--db", db, "--listen", "127.0.0.1:0", "--poll", "0.1"]);
  const line = await server.firstLine;
  const port = Number(line.match(/127\.0\.0\.1:(\d+)/)[1]);
  const base = `http://127.0.0.1:${port}`;
  browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
      "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  });
  const page = await browser.newPage({ viewport: { width: 1280, height: 900 } });
  const pageErrors = [];
  page.on("pageerror", (e) => pageErrors.push(e.message));

  // The list: every trial, then a filter.
  await page.goto(`${base}/#/`);
  await page.waitForSelector("#trials tbody tr");
  ok((await page.locator("#trials tbody tr").count()) === 10, "the trial list shows the 10 trials");
  ok((await page.locator("#count").textContent()) === "10 trials", "the list counts them");
  await page.goto(`${base}/#/?D_min=11`);
  await page.waitForFunction(() => document.querySelectorAll("#trials tbody tr").length === 6);
  ok(true, "the D_min filter leaves the 6 trials with D >= 11 mm");
  if (shots) await page.screenshot({ path: path.join(shots, "dashboard-list.png") });

  // A trial: M(t), the window shaded, the fit over it.
  await page.goto(`${base}/#/trial/7`);
  await page.waitForSelector("#plot-mass canvas");
  const info = await page.locator("#window-info").textContent();
  ok(/mass rule, t = [\d.]+ … [\d.]+ s/.test(info), `the window is stated (${info.slice(0, 40)}…)`);
  const q = await page.locator("#q-value").textContent();
  ok(q.startsWith("Q = 0.0"), `Q is shown (${q.slice(0, 30)}…)`);
  ok(/95 %: ± [\d.e-]+, ν = [\d.]+/.test(q), `the 95 % interval and its degrees of freedom are shown (${q.slice(0, 80)}…)`);
  // Pixels: inside the window the plot's background is shaded, outside it is not.
  const shade = await page.evaluate(() => {
    const u = window.siloflux.plots.mass;
    const el = document.getElementById("plot-mass");
    const t0 = Number(el.dataset.t0), t1 = Number(el.dataset.t1);
    const ctx = u.ctx;
    const y = Math.round(u.bbox.top + 4);
    const px = (t) => [...ctx.getImageData(Math.round(u.valToPos(t, "x", true)), y, 1, 1).data];
    return { inside: px((t0 + t1) / 2), before: px(Math.max(0.2, t0 / 4)), t0, t1 };
  });
  ok(shade.t1 > shade.t0, `the window t0 < t1 (${shade.t0.toFixed(2)}, ${shade.t1.toFixed(2)} s)`);
  ok(shade.inside[2] < shade.inside[0] - 10 && shade.inside[3] > 0, `inside the window the background is shaded (rgba ${shade.inside})`);
  ok(shade.before[3] === 0 || (shade.before[0] > 240 && shade.before[2] > 240), `before it, not (rgba ${shade.before})`);
  ok(await page.locator("#plot-resid canvas").count() > 0, "the residuals are plotted");
  // Q to the decimal place of its error, the error to two significant digits (the report's rule).
  const qm = q.match(/^Q = (-?\d+\.(\d+)) ± (\d+\.(\d+)) kg\/s/);
  // (the same decimals; the error's digits without its leading zeros are two)
  ok(qm && qm[2].length === qm[4].length && String(Number(qm[3].replace(".", ""))).length === 2, `Q is written to its error's two digits (${q.slice(0, 40)})`);
  // The cursor's reading, and uPlot's zoom: drag across a third of the plot, then double-click.
  const over = page.locator("#plot-mass .u-over");
  const box = await over.boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  const readout = await page.locator("#readout-mass").textContent();
  ok(/^t = \d+\.\d\d s, M = -?\d+\.\d\d g$/.test(readout), `the cursor's reading is shown (${readout})`);
  const span = () => page.evaluate(() => { const x = window.siloflux.plots.mass.scales.x; return x.max - x.min; });
  const full = await span();
  await page.mouse.move(box.x + box.width * 0.3, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width * 0.6, box.y + box.height / 2, { steps: 5 });
  await page.mouse.up();
  const zoomed = await span();
  ok(zoomed < 0.45 * full, `a drag zooms into that time (${full.toFixed(1)} s, then ${zoomed.toFixed(1)} s)`);
  await page.mouse.dblclick(box.x + box.width / 2, box.y + box.height / 2);
  ok(Math.abs(await span() - full) < 1e-6 * full, "a double-click shows all of it again");
  if (shots) await page.screenshot({ path: path.join(shots, "dashboard-trial.png") });

  // A bad trial id: the page says so.
  await page.goto(`${base}/#/trial/999`);
  await page.waitForSelector(".error");
  ok((await page.locator(".error").textContent()).includes("no trial '999'"), "an unknown trial is named");

  // The campaign.
  await page.goto(`${base}/#/campaign`);
  await page.waitForSelector("#groups tbody tr");
  ok((await page.locator("#groups tbody tr").count()) === 5, "the campaign has its 5 groups");
  ok(/φff = 0\.\d+/.test(await page.locator("#phi-ff").textContent()), "phi_ff is shown");
  ok(await page.locator("#plot-f canvas").count() > 0, "F vs D/d is plotted");
  const pfText = await page.locator("#phi-ff").textContent();
  ok(/; 10 trials in 5 groups$/.test(pfText), `the trials and groups are counted (${pfText})`);
  // Two groups (D 5 and 8 mm, D/d < 50): phi_ff cannot be estimated. The page says so in the
  // page's words and has a field for it; with 0.56 given, the campaign is analysed with it, and
  // the laws that two groups cannot fit say so, without an RMSE.
  await page.goto(`${base}/#/campaign?D_max=8`);
  await page.waitForSelector("#campaign-message");
  const msg = await page.locator("#campaign-message").textContent();
  ok(msg.includes("phi_ff=0.56") && !msg.includes("--phi-ff"), `the message names the page's parameter (${msg.slice(-90)})`);
  await page.locator("#phi-ff-form input[name=phi_ff]").fill("0.56");
  await page.locator("#phi-ff-form button").click();
  await page.waitForSelector("#groups tbody tr");
  ok((await page.locator("#groups tbody tr").count()) === 2, "with phi_ff given, the two groups are analysed");
  const pf2 = await page.locator("#phi-ff").textContent();
  ok(pf2.startsWith("φff = 0.56") && pf2.endsWith("4 trials in 2 groups"), `phi_ff is the one given (${pf2})`);
  const laws = await page.locator("#laws tbody tr").evaluateAll((rows) => rows.map((r) => [...r.cells].map((c) => c.textContent)));
  const unfitted = laws.filter((l) => l[1].startsWith("not fitted"));
  ok(unfitted.length > 0 && unfitted.every((l) => l[2] === "–" && !/\b1 points\b|\b1 groups\b/.test(l[1])),
     `a law not fitted has no RMSE (${unfitted.map((l) => `${l[0]}: ${l[1]} | ${l[2]}`).join("; ")})`);
  if (shots) await page.screenshot({ path: path.join(shots, "dashboard-campaign.png") });

  // Live: a simulated balance on a pty, `acquire` recording it, the browser watching.
  const link = path.join(dir, "balance");
  const scale = background(["sim-scale", "--symlink", link, "--flux-g-s", "50", "--open-at", "1", "--fill-g", "5000"]);
  await scale.firstLine;
  const acq = spawn(bin, ["acquire", "--port", link, "--db", db, "--duration", "12", "--quiet",
    "--grain", "glass-1.15", "--aperture", "D8.0"], { stdio: ["ignore", "ignore", "pipe"] });
  children.push(acq);
  let acqErr = "";
  acq.stderr.on("data", (d) => { acqErr += d; });
  const acqDone = new Promise((resolve) => acq.on("exit", resolve));
  let liveId = null;
  for (let i = 0; i < 100 && liveId === null; ++i) {
    const r = await (await fetch(`${base}/api/trials?status=recording`)).json();
    if (r.length) liveId = r[0].id;
    else await sleep(100);
  }
  ok(liveId === 11, `the new trial shows as recording (id ${liveId})`);
  await page.goto(`${base}/#/trial/${liveId}`);
  await page.waitForSelector("#live-count");
  await page.waitForFunction(() => Number(document.getElementById("live-count").textContent) > 0, null, { timeout: 10000 });
  const n1 = Number(await page.locator("#live-count").textContent());
  const m1 = await page.locator("#live-mass").textContent();
  await sleep(3000);
  const n2 = Number(await page.locator("#live-count").textContent());
  const m2 = await page.locator("#live-mass").textContent();
  ok(n2 >= n1 + 15, `the live plot grows: ${n1} then ${n2} samples 3 s later (10 Hz)`);
  ok(m2 !== m1 && /^[\d.-]+ g$/.test(m2), `the mass moves (${m1} then ${m2})`);
  const points = await page.evaluate(() => window.siloflux.plots.live.data[0].length);
  ok(points >= n2, `the plot holds the samples (${points})`);
  if (shots) await page.screenshot({ path: path.join(shots, "dashboard-live.png") });
  const code = await acqDone;
  ok(code === 0, `acquire ended cleanly (${code}) ${acqErr}`);
  await page.waitForFunction(() => document.getElementById("live-state").textContent.includes("ended"), null, { timeout: 10000 });
  const liveReadout = await page.locator("#readout-live").count();
  ok(liveReadout === 1, "the live plot has its cursor reading too");
  ok((await page.locator("#trial-status").textContent()) === "complete", "the badge says complete once the recording ends");
  ok((await page.locator("#live-state").textContent()).startsWith("recording ended"), "and the line says the recording ended");
  const stored = JSON.parse(sf("trials", "show", String(liveId), "--json"));
  const shown = await page.evaluate(() => window.siloflux.plots.live.data[0].length);
  ok(shown === stored.samples, `the live view received every stored sample (${shown} of ${stored.samples})`);

  // A simulated trial's pictures of the grains: `simulate` stores three slices through the axis
  // with the trial (250 grains, 1 s, on the memory transport: a few seconds); its page shows
  // them, each decoded by the browser at the PNG's size, with discs in colour (speed) on it.
  const simOut = JSON.parse(execFileSync(bin, ["simulate", "--db", db, "--grains", "250", "--silo-d", "20", "--D", "8",
    "--discharge-s", "1", "--drop-height-mm", "50", "--transport", "memory", "--quiet", "--json"], { encoding: "utf8" }));
  await page.goto(`${base}/#/trial/${simOut.trial_id}`);
  await page.waitForSelector("#pictures figure");
  await page.waitForFunction(() => [...document.querySelectorAll("#pictures img")].every((i) => i.complete && i.naturalWidth > 0), null, { timeout: 10000 });
  const pics = await page.evaluate(() => [...document.querySelectorAll("#pictures figure")].map((f) => {
    const img = f.querySelector("img");
    const c = document.createElement("canvas");
    c.width = img.naturalWidth;
    c.height = img.naturalHeight;
    const ctx = c.getContext("2d");
    ctx.drawImage(img, 0, 0);
    const d = ctx.getImageData(0, 0, c.width, c.height).data;
    let coloured = 0;
    for (let k = 0; k < d.length; k += 4) {
      const hi = Math.max(d[k], d[k + 1], d[k + 2]), lo = Math.min(d[k], d[k + 1], d[k + 2]);
      if (hi - lo > 60) ++coloured;
    }
    return { name: f.dataset.name, w: img.naturalWidth, h: img.naturalHeight, caption: f.querySelector("figcaption").textContent, coloured, shown: img.getBoundingClientRect().width };
  }));
  ok(pics.map((p) => p.name).join(",") === "slice_opening,slice_mid,slice_end", `the trial page shows its three slices (${pics.map((p) => p.name)})`);
  ok(pics.every((p) => p.w === 1004 && p.h > 300 && p.shown > 100), `each decoded at its size and drawn on the page (${pics.map((p) => `${p.w}x${p.h} shown ${Math.round(p.shown)} px`).join("; ")})`);
  ok(pics.every((p) => p.coloured > 2000), `each has grains in colour on it (${pics.map((p) => p.coloured).join(", ")} coloured pixels)`);
  ok(pics.every((p) => /\(t = [\d.]+ s\): the grains in a slice/.test(p.caption)), `each is captioned (${pics[1].caption})`);
  if (shots) await page.locator("#pictures").screenshot({ path: path.join(shots, "dashboard-pictures.png") });
  ok(pageErrors.length === 0, `no script errors (${pageErrors.join("; ")})`);
  console.log(`1..${checks}`);
}

let failed = false;
try {
  await main();
} catch (e) {
  failed = true;
  console.error(`not ok - ${e.stack || e}`);
} finally {
  if (browser) await browser.close().catch(() => {});
  for (const c of children) if (c.exitCode === null) c.kill("SIGTERM");
  await sleep(300);
  fs.rmSync(dir, { recursive: true, force: true });
}
process.exit(failed ? 1 : 0);
