// The dashboard's running flux (web/src/running.js) against the terminal's
// (analysis::RunningFlux, through tests/running_flux_probe) on the same readings: a flow that
// starts, changes, pauses, repeats a time stamp and runs for minutes. Each value must agree to
// 1e-9 relative (both are the centred least-squares slope summed in the same order; the bound
// leaves room for a compiler's contraction of a multiply-add), and both must say "none" at the
// same readings. Usage: node running.test.mjs PROBE
import { spawnSync } from "node:child_process";
import { runningSlope } from "../../web/src/running.js";

const probe = process.argv[2];
if (!probe) { console.error("usage: node running.test.mjs PROBE"); process.exit(2); }

// Readings at 10 Hz: 2 s still, 100 g/s, 250 g/s from 20 s, a 3 s pause (no readings) at 60 s,
// two readings sharing a stamp at 70 s, noise of 0.05 g from a fixed-seed generator.
let seed = 12345;
const noise = () => { seed = (seed * 1103515245 + 12345) % 2147483648; return (seed / 2147483648 - 0.5) * 0.1; };
const ts = [], ms = [];
for (let i = 0; i < 3000; ++i) {
  let t = 0.1 * i;
  if (t >= 60 && t < 63) continue;
  if (i === 700) t = ts[ts.length - 1];
  const m = t < 2 ? 0 : t < 20 ? 100 * (t - 2) : 1800 + 250 * (t - 20);
  ts.push(t); ms.push(m + noise());
}
const input = ts.map((t, i) => `${t.toPrecision(17)} ${ms[i].toPrecision(17)}`).join("\n") + "\n";
const run = spawnSync(probe, [], { input, encoding: "utf8" });
if (run.status !== 0) { console.error(`the probe failed: ${run.stderr}`); process.exit(1); }
const cpp = run.stdout.trim().split("\n");
if (cpp.length !== ts.length) { console.error(`the probe gave ${cpp.length} values for ${ts.length} readings`); process.exit(1); }
let bad = 0, compared = 0;
for (let k = 1; k <= ts.length; ++k) {
  // The readings as parsed by the probe: the same doubles (17 significant digits round-trip).
  const js = runningSlope(ts.slice(0, k).map((t) => Number(t.toPrecision(17))),
                          ms.slice(0, k).map((m) => Number(m.toPrecision(17))), 5);
  const c = cpp[k - 1] === "null" ? null : Number(cpp[k - 1]);
  if ((js === null) !== (c === null)) { if (bad++ < 5) console.error(`reading ${k}: js ${js}, c++ ${c}`); continue; }
  if (js === null) continue;
  ++compared;
  if (Math.abs(js - c) > 1e-9 * Math.max(1, Math.abs(c))) { if (bad++ < 5) console.error(`reading ${k}: js ${js}, c++ ${c}`); }
}
if (compared < 2900) { console.error(`only ${compared} values compared`); process.exit(1); }
if (bad) { console.error(`${bad} readings differ`); process.exit(1); }
console.log(`running flux: the dashboard and the terminal agree at all ${compared} readings`);
