// Numbers as the report writes them (report/numbers.cpp): a value with its standard error, the
// error to two significant digits and the value to the same decimal place, "0.250012 ± 0.000027".
// tests/web/numbers.test.mjs checks these against the C++ (tests/numbers_probe) on the same
// values.

function decimalsForTwoDigits(x) {
  if (!(Math.abs(x) > 0) || !Number.isFinite(x)) return 6;
  return Math.min(15, Math.max(0, 1 - Math.floor(Math.log10(Math.abs(x)))));
}

// C's %.6g: six significant digits, trailing zeros dropped, an exponent outside 1e-4 .. 1e6.
function sixDigits(v) {
  if (!Number.isFinite(v)) return String(v);
  if (v === 0) return "0";
  const exp = Math.floor(Math.log10(Math.abs(Number(v.toPrecision(6)))));
  if (exp < -4 || exp >= 6) {
    const [m, e] = v.toExponential(5).split("e");
    const mant = m.includes(".") ? m.replace(/0+$/, "").replace(/\.$/, "") : m;
    const n = Number(e);
    return `${mant}e${n < 0 ? "-" : "+"}${String(Math.abs(n)).padStart(2, "0")}`;
  }
  const f = v.toFixed(Math.max(0, 5 - exp));
  return f.includes(".") ? f.replace(/0+$/, "").replace(/\.$/, "") : f;
}

// A number to two significant digits, in fixed notation ("0.0000046").
export function twoDigits(x) {
  if (x === null || x === undefined || Number.isNaN(x)) return "–";
  return x.toFixed(decimalsForTwoDigits(x));
}

export function withError(value, se) {
  if (value === null || value === undefined || Number.isNaN(value)) return "–";
  if (se === null || se === undefined || !Number.isFinite(se)) return `${sixDigits(value)} ± (unknown)`;
  if (!(se > 0)) return `${sixDigits(value)} ± 0`;
  const d = decimalsForTwoDigits(se);
  return `${value.toFixed(d)} ± ${se.toFixed(d)}`;
}

// "1 trial", "3 trials".
export function count(n, noun, plural = `${noun}s`) {
  return `${n} ${n === 1 ? noun : plural}`;
}
