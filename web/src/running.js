// The running flux of the live page: the least-squares slope of M(t) over the last `span`
// seconds, in g/s; null with fewer than 5 readings or no spread in time. The same quantity as
// the terminal's live line (analysis::RunningFlux, which uses the analysis's one line fit):
// tests/web/running.test.mjs checks the two against each other on the same readings.
export function runningSlope(ts, ms, span) {
  const n = ts.length;
  if (n === 0) return null;
  const tEnd = ts[n - 1];
  let i0 = n;
  while (i0 > 0 && ts[i0 - 1] >= tEnd - span) --i0;
  const k = n - i0;
  if (k < 5 || !(tEnd > ts[i0])) return null;
  // Centred sums, as the C++ fit: exact for an exact line, and no loss at large t.
  let mt = 0, mm = 0;
  for (let i = i0; i < n; ++i) { mt += ts[i]; mm += ms[i]; }
  mt /= k; mm /= k;
  let sxx = 0, sxy = 0;
  for (let i = i0; i < n; ++i) { sxx += (ts[i] - mt) * (ts[i] - mt); sxy += (ts[i] - mt) * (ms[i] - mm); }
  return sxx > 0 ? sxy / sxx : null;
}
