// Pure logic of the mosaic builder: which listed DEMs can be blended, the priority order
// (highest first) as DEMs are ticked and moved, the form's checks and the body of
// POST /api/mosaics, and the links to the queued job and to the review of its result.
import type { MosaicRequest } from "../api/types";
import type { Dem } from "../review/api";

/** The blending length the server uses when none is given (cells, as ASP's dem_mosaic). */
export const BLEND_PX_DEFAULT = 14;
/** A mosaic name: a file stem (server/review/dems.py MOSAIC_STEM). */
export const NAME_PATTERN = /^[A-Za-z0-9_][A-Za-z0-9_.-]*$/;
export const NAME_MAX = 100;

/** The DEMs to blend (job stage DEMs and mosaics) and the reference DTMs to lay beneath. */
export function splitDems(dems: Dem[]): { blendable: Dem[]; dtms: Dem[] } {
  return { blendable: dems.filter((dem) => dem.kind !== "dtm"), dtms: dems.filter((dem) => dem.kind === "dtm") };
}

/** The priority order after ticking (``picked``) or unticking ``id``: a ticked DEM comes
 * last (below those picked before it), an unticked one leaves the order. */
export function toggle(order: readonly string[], id: string, picked: boolean): string[] {
  const rest = order.filter((other) => other !== id);
  return picked ? [...rest, id] : rest;
}

/** ``order`` with ``id`` moved ``step`` places (negative: up, to a higher priority), kept
 * inside the list. */
export function move(order: readonly string[], id: string, step: number): string[] {
  const from = order.indexOf(id);
  if (from < 0) return [...order];
  const to = Math.min(Math.max(from + step, 0), order.length - 1);
  const moved = order.filter((other) => other !== id);
  moved.splice(to, 0, id);
  return moved;
}

/** What the form holds, as typed. */
export interface MosaicFields {
  name: string;
  /** DEM ids, highest priority first. */
  order: readonly string[];
  /** A reference DTM id, or "" for none. */
  reference: string;
  blendPx: string;
  /** Metres, or "" for the first DEM's posting. */
  posting: string;
}

export type MosaicField = "name" | "dems" | "blend_px" | "posting_m";

export interface FieldProblem {
  field: MosaicField;
  message: string;
}

/** Every problem of the form, each naming its field (the server checks the same again). */
export function problems(fields: MosaicFields): FieldProblem[] {
  const found: FieldProblem[] = [];
  const name = fields.name.trim();
  if (!name) found.push({ field: "name", message: "give the mosaic a name" });
  else if (name.length > NAME_MAX) found.push({ field: "name", message: `the name is longer than ${NAME_MAX} characters` });
  else if (!NAME_PATTERN.test(name)) {
    found.push({ field: "name", message: "the name must be a file stem: letters, digits, _ . - (not first: . or -), no spaces" });
  }
  if (fields.order.length === 0) found.push({ field: "dems", message: "tick one DEM or more to blend" });
  const blend = Number(fields.blendPx);
  if (fields.blendPx.trim() === "" || !Number.isInteger(blend) || blend <= 0) {
    found.push({ field: "blend_px", message: "the blending length must be a whole number of pixels above 0" });
  }
  const posting = Number(fields.posting);
  if (fields.posting.trim() !== "" && !(Number.isFinite(posting) && posting > 0)) {
    found.push({ field: "posting_m", message: "the posting must be a number of metres above 0, or empty" });
  }
  return found;
}

/** The body of POST /api/mosaics; an Error with every problem when the form has some. */
export function mosaicRequest(fields: MosaicFields): MosaicRequest {
  const found = problems(fields);
  if (found.length) throw new Error(found.map((problem) => problem.message).join("; "));
  const request: MosaicRequest = { name: fields.name.trim(), dems: [...fields.order], blend_px: Number(fields.blendPx) };
  if (fields.reference) request.reference_dtm = fields.reference;
  if (fields.posting.trim() !== "") request.posting_m = Number(fields.posting);
  return request;
}

/** A name for a new mosaic from the time (UTC): mosaic-YYYYMMDD-HHMM. */
export function defaultName(now: Date): string {
  const text = now.toISOString();
  return `mosaic-${text.slice(0, 10).replaceAll("-", "")}-${text.slice(11, 16).replace(":", "")}`;
}

/** The jobs page showing job ``jobId``. */
export const jobLink = (jobId: string): string => `jobs.html?id=${encodeURIComponent(jobId)}`;

/** The DEM id of a finished mosaic job's result (its mosaic stage's DEM). */
export const mosaicDemId = (jobId: string): string => `job:${jobId}:mosaic`;

/** The review page opening the result of mosaic job ``jobId``. */
export const reviewLink = (jobId: string): string => `review.html?dem=${encodeURIComponent(mosaicDemId(jobId))}`;
