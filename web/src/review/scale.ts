// Pure maths of the profile chart: linear scales, round tick values, and the SVG path of a
// series with gaps where a sample has no value (no-data in the DEM or the reference).

/** A linear map from ``domain`` to ``range`` (either may run backwards, as screen y does);
 * a zero-width domain maps everything to the range's middle. */
export function linearScale(domain: [number, number], range: [number, number]): (value: number) => number {
  const [d0, d1] = domain;
  const [r0, r1] = range;
  if (d1 === d0) return () => (r0 + r1) / 2;
  const k = (r1 - r0) / (d1 - d0);
  return (value) => r0 + (value - d0) * k;
}

/** A step of 1, 2 or 5 times a power of ten near ``span / count``. */
export function niceStep(span: number, count: number): number {
  const raw = Math.abs(span) / Math.max(1, count);
  if (!(raw > 0) || !Number.isFinite(raw)) return 1;
  const power = 10 ** Math.floor(Math.log10(raw));
  const fraction = raw / power;
  const nice = fraction < 1.5 ? 1 : fraction < 3.5 ? 2 : fraction < 7.5 ? 5 : 10;
  return nice * power;
}

/** Multiples of the nice step that lie in [min, max] (about ``count`` of them). */
export function ticks(min: number, max: number, count = 5): number[] {
  const step = niceStep(max - min, count);
  const first = Math.ceil(min / step - 1e-9);
  const last = Math.floor(max / step + 1e-9);
  const values: number[] = [];
  for (let i = first; i <= last; i += 1) values.push(Number((i * step).toPrecision(12)));
  return values;
}

/** [min, max] of the finite values, widened by ``pad`` of the span each side (and to
 * +-0.5 around a single value); [0, 1] when there is none. */
export function extentOf(values: (number | null)[], pad = 0.05): [number, number] {
  let min = Infinity;
  let max = -Infinity;
  for (const value of values) {
    if (value === null || !Number.isFinite(value)) continue;
    if (value < min) min = value;
    if (value > max) max = value;
  }
  if (min > max) return [0, 1];
  if (min === max) return [min - 0.5, max + 0.5];
  const margin = (max - min) * pad;
  return [min - margin, max + margin];
}

/** The SVG path ("M x y L x y ...") through the points whose y is a number, starting a new
 * piece after each null so that gaps stay gaps; coordinates rounded to 0.01 px. */
export function seriesPath(xs: number[], ys: (number | null)[], sx: (v: number) => number, sy: (v: number) => number): string {
  const parts: string[] = [];
  let drawing = false;
  for (let i = 0; i < xs.length; i += 1) {
    const y = ys[i];
    if (y === null || !Number.isFinite(y)) {
      drawing = false;
      continue;
    }
    parts.push(`${drawing ? "L" : "M"}${round(sx(xs[i]))} ${round(sy(y))}`);
    drawing = true;
  }
  return parts.join(" ");
}

const round = (value: number) => Math.round(value * 100) / 100;
