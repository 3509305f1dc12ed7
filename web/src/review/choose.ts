// Pure choices of the review page: which DEM a job link opens, the profile line typed as
// text, and the validation figures picked out of a job's figures.json.
import type { Dem, MapPoint } from "./api";

/** Stage DEMs of a job, most finished first: the one a "Review" link of a job opens. */
const STAGE_ORDER = ["mosaic", "fill", "offset", "align", "grid"];

/** The DEM to show: ``wanted`` when listed, else the most finished DEM of ``jobId``, else
 * the first job DEM, else the first DEM; null for an empty list. */
export function chooseDem(dems: Dem[], wanted: string | null, jobId: string | null): Dem | null {
  const exact = dems.find((dem) => dem.id === wanted);
  if (exact) return exact;
  const rank = (dem: Dem) => {
    const index = STAGE_ORDER.indexOf(dem.stage ?? "");
    return index < 0 ? STAGE_ORDER.length : index;
  };
  const ofJob = dems.filter((dem) => jobId !== null && dem.job_id === jobId).sort((a, b) => rank(a) - rank(b));
  return ofJob[0] ?? dems.find((dem) => dem.kind === "job") ?? dems[0] ?? null;
}

/** Vertices typed as "x y; x y; ..." (map metres, comma or space between x and y); throws
 * an Error naming the bad vertex, or when fewer than two are given. */
export function parseLine(text: string): MapPoint[] {
  const pieces = text.split(";").map((piece) => piece.trim()).filter(Boolean);
  const line = pieces.map((piece, i) => {
    const numbers = piece.split(/[\s,]+/).map(Number);
    if (numbers.length !== 2 || !numbers.every(Number.isFinite)) {
      throw new Error(`vertex ${i + 1} ("${piece}") is not two numbers "x y" in metres`);
    }
    return [numbers[0], numbers[1]] as MapPoint;
  });
  if (line.length < 2) throw new Error("a profile needs two vertices or more, as \"x y; x y\"");
  return line;
}

/** The text form of a line, as parseLine reads it (0.01 m). */
export const formatLine = (line: MapPoint[]): string =>
  line.map(([x, y]) => `${x.toFixed(2)} ${y.toFixed(2)}`).join("; ");

export interface FigureRow {
  key: string;
  label: string;
  value: number | null;
  unit: string;
}

const asNumber = (value: unknown): number | null => (typeof value === "number" && Number.isFinite(value) ? value : null);

/** The headline validation figures of a job's figures.json (the native-posting comparison
 * with the reference): RMSE, NMAD, bias, LE90 (m), void fraction (share), horizontal offset
 * (m east, north, magnitude). Missing ones are null. */
export function validationRows(validation: Record<string, unknown>): FigureRow[] {
  const native = (validation.native ?? {}) as Record<string, unknown>;
  const offset = (validation.horizontal_offset ?? {}) as Record<string, unknown>;
  return [
    { key: "rmse", label: "RMSE", value: asNumber(native.rmse), unit: "m" },
    { key: "nmad", label: "NMAD", value: asNumber(native.nmad), unit: "m" },
    { key: "bias", label: "Bias (DEM − reference)", value: asNumber(native.bias), unit: "m" },
    { key: "le90", label: "LE90", value: asNumber(native.le90), unit: "m" },
    { key: "void_fraction", label: "Void fraction", value: asNumber(validation.void_fraction), unit: "%" },
    { key: "offset_east", label: "Horizontal offset east", value: asNumber(offset.east_m), unit: "m" },
    { key: "offset_north", label: "Horizontal offset north", value: asNumber(offset.north_m), unit: "m" },
    { key: "offset", label: "Horizontal offset", value: asNumber(offset.magnitude_m), unit: "m" },
  ];
}
