// The dashboard's numbers (web/src/numbers.js) against the report's (report/numbers.cpp,
// through tests/numbers_probe) on the same values: a Q and its error at every scale the bench,
// the DEM and a campaign give, an error of 0, an error that is not finite, negative values.
// The strings must be the same, character for character. Usage: node numbers.test.mjs PROBE
import { spawnSync } from "node:child_process";
import { withError, twoDigits } from "../../web/src/numbers.js";

const probe = process.argv[2];
if (!probe) { console.error("usage: node numbers.test.mjs PROBE"); process.exit(2); }

const cases = [[0.250012345, 0.0000273], [0.0188912741, 7.7e-8], [4.5, 0.12], [1234.5678, 3.4],
  [0.55, 0], [0.5491, Infinity], [-0.0123, 0.00045], [13.8, 0.2], [0.00027, 0.0000123], [1e-9, 3e-12],
  [0.7123456, 0.0099], [2.5, 0.096], [12345678, 0.5], [0.3, 1.5e-16]];
// And a spread of values from a fixed-seed generator: values 1e-4 .. 1e2, errors 1e-7 .. 1 of them.
let seed = 4242;
const rnd = () => { seed = (seed * 1103515245 + 12345) % 2147483648; return seed / 2147483648; };
for (let i = 0; i < 300; ++i) {
  const v = 10 ** (-4 + 6 * rnd()) * (rnd() < 0.1 ? -1 : 1);
  cases.push([v, Math.abs(v) * 10 ** (-7 + 7 * rnd())]);
}
const input = cases.map(([v, s]) => `${v.toPrecision(17)} ${Number.isFinite(s) ? s.toPrecision(17) : "inf"}`).join("\n") + "\n";
const run = spawnSync(probe, [], { input, encoding: "utf8" });
if (run.status !== 0) { console.error(`the probe failed: ${run.stderr}`); process.exit(1); }
const cpp = run.stdout.trim().split("\n");
if (cpp.length !== cases.length) { console.error(`the probe gave ${cpp.length} lines for ${cases.length} values`); process.exit(1); }
let bad = 0;
cases.forEach(([v, s], k) => {
  const [cv, ctwo] = cpp[k].split("\t");
  const a = Number(v.toPrecision(17)), b = Number.isFinite(s) ? Number(s.toPrecision(17)) : s;
  const jv = withError(a, b), jtwo = Number.isFinite(b) ? twoDigits(b) : null;
  if (jv !== cv) { if (bad++ < 10) console.error(`${v} ± ${s}: js '${jv}', c++ '${cv}'`); }
  if (jtwo !== null && jtwo !== ctwo) { if (bad++ < 10) console.error(`two digits of ${s}: js '${jtwo}', c++ '${ctwo}'`); }
});
if (bad) { console.error(`${bad} of ${cases.length} differ`); process.exit(1); }
console.log(`ok - the dashboard writes ${cases.length} values with their errors as the report does`);
