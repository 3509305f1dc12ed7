// A region drawn on the catalog map as the API's lon/lat box
// ("lon_min,lat_min,lon_max,lat_max", 0..360 east, lon_min > lon_max across the 0/360 seam).
import { fromMap, lon360, ringToMap, type MapProjectionName } from "./projections";

export interface LonLatBox {
  lonMin: number;
  latMin: number;
  lonMax: number;
  latMax: number;
}

/** Points along the edges of a map rectangle [minX, minY, maxX, maxY], ``steps`` per edge. */
export function densifyExtent(extent: number[], steps = 32): [number, number][] {
  const [x0, y0, x1, y1] = extent;
  const points: [number, number][] = [];
  for (let i = 0; i < steps; i += 1) {
    const t = i / steps;
    points.push([x0 + (x1 - x0) * t, y0], [x1, y0 + (y1 - y0) * t]);
    points.push([x1 - (x1 - x0) * t, y1], [x0, y1 - (y1 - y0) * t]);
  }
  return points;
}

/** The shortest arc of longitudes (0..360 east) holding every given longitude:
 * [start, end], start > end when it crosses the 0/360 seam. */
export function longitudeArc(longitudes: number[]): [number, number] {
  const sorted = longitudes.map(lon360).sort((a, b) => a - b);
  let gap = sorted[0] + 360 - sorted[sorted.length - 1];
  let start = sorted[0];
  let end = sorted[sorted.length - 1];
  for (let i = 1; i < sorted.length; i += 1) {
    if (sorted[i] - sorted[i - 1] > gap) {
      gap = sorted[i] - sorted[i - 1];
      start = sorted[i];
      end = sorted[i - 1];
    }
  }
  return [start, end];
}

/** The lon/lat box covering a rectangle drawn in map coordinates; a rectangle holding a pole
 * covers every longitude up to that pole. */
export function boxOfMapExtent(name: MapProjectionName, extent: number[]): LonLatBox {
  const lonLats = densifyExtent(extent).map(([x, y]) => fromMap(name, x, y));
  const lats = lonLats.map(([, lat]) => lat);
  let latMin = Math.min(...lats);
  let latMax = Math.max(...lats);
  const [x0, y0, x1, y1] = extent;
  const holdsPole = name !== "equirectangular" && x0 <= 0 && x1 >= 0 && y0 <= 0 && y1 >= 0;
  if (holdsPole) {
    if (name === "south") latMin = -90;
    else latMax = 90;
    return { lonMin: 0, lonMax: 360, latMin, latMax };
  }
  const [lonMin, lonMax] = longitudeArc(lonLats.map(([lon]) => lon));
  return { lonMin, latMin, lonMax, latMax };
}

const floor4 = (value: number) => Math.floor(value * 1e4) / 1e4;
const ceil4 = (value: number) => Math.ceil(value * 1e4) / 1e4;

/** The API form of a box, rounded outwards to 1e-4 degree. */
export function formatBox(box: LonLatBox): string {
  const clamp = (value: number, low: number, high: number) => Math.min(high, Math.max(low, value));
  return [
    clamp(floor4(box.lonMin), 0, 360),
    clamp(floor4(box.latMin), -90, 90),
    clamp(ceil4(box.lonMax), 0, 360),
    clamp(ceil4(box.latMax), -90, 90),
  ].join(",");
}

/** Parse the API form; null when it is not four numbers in range. */
export function parseBox(text: string | null): LonLatBox | null {
  if (!text) return null;
  const parts = text.split(",").map(Number);
  if (parts.length !== 4 || parts.some((part) => !Number.isFinite(part))) return null;
  const [lonMin, latMin, lonMax, latMax] = parts;
  const lonOk = [lonMin, lonMax].every((lon) => lon >= 0 && lon <= 360);
  if (!lonOk || latMin < -90 || latMax > 90 || latMin > latMax) return null;
  return { lonMin, latMin, lonMax, latMax };
}

/** The outline of a lon/lat box in map coordinates (its edges densified, so that it curves
 * as the projection bends parallels and meridians), flat as ringToMap's. */
export function boxOutline(name: MapProjectionName, box: LonLatBox, steps = 48): number[] {
  const lonSpan = box.lonMax >= box.lonMin ? box.lonMax - box.lonMin : box.lonMax + 360 - box.lonMin;
  const ring: number[][] = [];
  for (let i = 0; i <= steps; i += 1) ring.push([box.lonMin + (lonSpan * i) / steps, box.latMin]);
  for (let i = 0; i <= steps; i += 1) ring.push([box.lonMin + lonSpan - (lonSpan * i) / steps, box.latMax]);
  ring.push(ring[0]);
  return ringToMap(name, ring);
}

/** A box in words: "24.95° E to 25.05° E, 13.05° S to 12.95° S" (0..360 east; "across
 * 0/360" when it wraps), to 4 decimals with trailing zeros dropped. */
export function describeBox(box: LonLatBox): string {
  const lon = (value: number) => `${Number(value.toFixed(4))}° E`;
  const lat = (value: number) => (value === 0 ? "0°" : `${Number(Math.abs(value).toFixed(4))}° ${value < 0 ? "S" : "N"}`);
  const seam = box.lonMin > box.lonMax ? " (across 0/360)" : "";
  return `${lon(box.lonMin)} to ${lon(box.lonMax)}${seam}, ${lat(box.latMin)} to ${lat(box.latMax)}`;
}

/** The box of a lon/lat ring (degrees; longitudes continuous, as GeoJSON footprints). */
export function ringBox(ring: number[][]): LonLatBox {
  const [lonMin, lonMax] = longitudeArc(ring.map(([lon]) => lon));
  const lats = ring.map(([, lat]) => lat);
  return { lonMin, lonMax, latMin: Math.min(...lats), latMax: Math.max(...lats) };
}

/** Longitude span of a box, degrees (0..360), across the seam when lonMin > lonMax. */
const lonSpan = (box: LonLatBox) => (box.lonMax >= box.lonMin ? box.lonMax - box.lonMin : box.lonMax + 360 - box.lonMin);

/** The fraction (0..1) of box ``inner``'s lon/lat area inside box ``outer`` (both under the
 * seam rule; degrees of longitude weighted alike, which at the size of a pair's footprint
 * is its area fraction). */
export function coveredFraction(inner: LonLatBox, outer: LonLatBox): number {
  const width = lonSpan(inner);
  const height = inner.latMax - inner.latMin;
  const dLat = Math.max(0, Math.min(inner.latMax, outer.latMax) - Math.max(inner.latMin, outer.latMin));
  // Longitudes measured east from the inner box's start, so both arcs are plain intervals.
  const start = (((outer.lonMin - inner.lonMin) % 360) + 360) % 360;
  const arcs = [[start, start + lonSpan(outer)], [start - 360, start - 360 + lonSpan(outer)]];
  const dLon = arcs.reduce((sum, [a, b]) => sum + Math.max(0, Math.min(width, b) - Math.max(0, a)), 0);
  if (width === 0 || height === 0) return 0;
  return Math.min(1, (dLon * dLat) / (width * height));
}

/** Parse "lon, lat" (degrees; spaces, a comma or both between them; east longitudes
 * 0..360 or -180..180); null when it is not two numbers with the latitude in -90..90. */
export function parseLonLat(text: string): [number, number] | null {
  const parts = text.trim().split(/[\s,]+/).map(Number);
  if (parts.length !== 2 || !parts.every(Number.isFinite)) return null;
  const [lon, lat] = parts;
  if (lat < -90 || lat > 90 || lon < -180 || lon > 360) return null;
  return [lon360(lon), lat];
}
