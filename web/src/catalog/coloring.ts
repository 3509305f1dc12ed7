// Colouring of footprints by one attribute: a continuous ramp over the attribute's range
// (sun elevation, date, pixel resolution, orbit) or one colour per category (raw or
// calibrated). Pure: the map applies the colours, the legend shows the scale.
import type { FootprintProperties } from "../api/types";

export type ColorAttribute = "sun_elevation" | "processing_level" | "date" | "resolution" | "orbit";

interface AttributeSpec {
  label: string;
  /** Numeric value for a ramp; undefined for a categorical attribute. */
  value?: (p: FootprintProperties) => number | null;
  category?: (p: FootprintProperties) => string;
  format?: (value: number) => string;
}

const day = (ms: number) => new Date(ms).toISOString().slice(0, 10);

export const COLOR_ATTRIBUTES: Record<ColorAttribute, AttributeSpec> = {
  sun_elevation: { label: "Sun elevation (°)", value: (p) => p.sun_elevation_deg, format: (v) => v.toFixed(1) },
  processing_level: { label: "Processing level", category: (p) => p.processing_level },
  date: { label: "Acquisition date", value: (p) => Date.parse(p.start_utc), format: day },
  resolution: { label: "Pixel resolution (m)", value: (p) => p.pixel_resolution_m, format: (v) => v.toFixed(3) },
  orbit: { label: "Orbit number", value: (p) => p.orbit_number, format: (v) => v.toFixed(0) },
};

/** Stops of a perceptually ordered ramp (dark blue, teal, green, yellow). */
const RAMP: [number, number, number][] = [
  [68, 1, 84],
  [59, 82, 139],
  [33, 145, 140],
  [94, 201, 98],
  [253, 231, 37],
];

const CATEGORY_COLORS: Record<string, string> = { raw: "#e8743b", calibrated: "#19a1e6" };
const FALLBACK_COLORS = ["#c0392b", "#8e44ad", "#16a085", "#d35400"];
export const MISSING_COLOR = "#9e9e9e";

/** The ramp colour at ``t`` in 0..1 (clamped), as "rgb(r, g, b)". */
export function rampColor(t: number): string {
  const clamped = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0));
  const position = clamped * (RAMP.length - 1);
  const i = Math.min(RAMP.length - 2, Math.floor(position));
  const f = position - i;
  const [r, g, b] = RAMP[i].map((c, k) => Math.round(c + (RAMP[i + 1][k] - c) * f));
  return `rgb(${r}, ${g}, ${b})`;
}

/** ``t`` rounded to one of RAMP_LEVELS levels, so that footprints share a few styles. */
const RAMP_LEVELS = 64;
const quantize = (t: number) => Math.round(t * (RAMP_LEVELS - 1)) / (RAMP_LEVELS - 1);

export interface LegendEntry {
  color: string;
  text: string;
}

export interface Coloring {
  colors: string[];
  legend: LegendEntry[];
  title: string;
}

/** One colour per footprint and the legend, for ``attribute``. */
export function colorFootprints(props: FootprintProperties[], attribute: ColorAttribute): Coloring {
  const spec = COLOR_ATTRIBUTES[attribute];
  if (spec.category) {
    const names = [...new Set(props.map(spec.category))].sort();
    const palette = new Map(names.map((name, i) => [name, CATEGORY_COLORS[name] ?? FALLBACK_COLORS[i % 4]]));
    return {
      title: spec.label,
      colors: props.map((p) => palette.get(spec.category!(p))!),
      legend: names.map((name) => ({ color: palette.get(name)!, text: name })),
    };
  }
  const values = props.map((p) => spec.value!(p));
  const known = values.filter((v): v is number => v !== null && Number.isFinite(v));
  const low = known.length ? Math.min(...known) : 0;
  const high = known.length ? Math.max(...known) : 1;
  const span = high - low || 1;
  const steps = 5;
  const legend = Array.from({ length: steps }, (_, i) => ({
    color: rampColor(i / (steps - 1)),
    text: spec.format!(low + (span * i) / (steps - 1)),
  }));
  if (known.length < values.length) legend.push({ color: MISSING_COLOR, text: "not in the label" });
  return {
    title: spec.label,
    colors: values.map((v) => (v === null || !Number.isFinite(v) ? MISSING_COLOR : rampColor(quantize((v - low) / span)))),
    legend,
  };
}
