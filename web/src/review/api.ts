// Types and calls of the DEM review endpoints (server/api/routers/dems.py, server/api/schemas.py):
// lengths and heights in metres, map coordinates in the DEM's own CRS (metres).
import { ApiError, detailMessage, queryString, request, send } from "../api/client";

export type MapPoint = [number, number];

export interface Dem {
  id: string;
  kind: "job" | "mosaic" | "dtm";
  label: string;
  job_id: string | null;
  stage: string | null;
  width: number;
  height: number;
  posting_m: number;
  reference: string | null;
  modified: string;
}

export interface DemDetail extends Dem {
  crs_proj: string;
  bounds: { left: number; bottom: number; right: number; top: number };
  lonlat: { lon_min: number; lon_max: number; lat_min: number; lat_max: number };
  height_min_m: number | null;
  height_max_m: number | null;
  nodata_fraction: number;
  reference_label: string | null;
  /** The job's 95-validate/figures.json, when the job ran validation. */
  validation: Record<string, unknown> | null;
  has_ortho: boolean;
  profiles: number;
}

export interface DemTiles {
  crs: string;
  extent: [number, number, number, number];
  origin: [number, number];
  tile_size: number;
  max_zoom: number;
  /** Metres per tile pixel, zoom 0 first. */
  resolutions: number[];
  url: string;
  styles: string[];
  layers: string[];
}

export interface Legend {
  style: string;
  units: string;
  min: number;
  max: number;
  stops: { value: number; color: string }[];
}

export interface ProfileSample {
  distance_m: number;
  x: number;
  y: number;
  dem_m: number | null;
  reference_m: number | null;
  difference_m: number | null;
}

export interface ProfileFigures {
  length_m: number;
  count: number;
  rmse: number | null;
  bias: number | null;
  nmad: number | null;
  std: number | null;
  median: number | null;
  min: number | null;
  max: number | null;
}

export interface ProfileResult {
  samples: ProfileSample[];
  figures: ProfileFigures;
  spacing_m: number;
  reference: string | null;
}

export interface SavedProfile {
  id: string;
  name: string;
  dem: string;
  created: string;
  lonlat: MapPoint[];
  line: MapPoint[];
}

export interface View3d {
  url: string;
  vertices: number;
  faces: number;
  notes: string[];
}

const base = (id: string) => `/api/dems/${encodeURIComponent(id)}`;

/** The address of the profile CSV (POST the same body as for the JSON profile). */
export const profileCsvPath = (id: string) => `${base(id)}/profile${queryString({ format: "csv" })}`;

export const demApi = {
  dems: () => request<Dem[]>("/api/dems"),
  dem: (id: string) => request<DemDetail>(base(id)),
  tiles: (id: string) => request<DemTiles>(`${base(id)}/tiles`),
  legend: (id: string, style: string) => request<Legend>(`${base(id)}/legend${queryString({ style })}`),
  profile: (id: string, line: MapPoint[]) => send<ProfileResult>(`${base(id)}/profile`, { line }),
  profiles: (id: string) => request<SavedProfile[]>(`${base(id)}/profiles`),
  saveProfile: (id: string, name: string, line: MapPoint[]) => send<SavedProfile>(`${base(id)}/profiles`, { name, line }),
  deleteProfile: (id: string, profileId: string) =>
    request<null>(`${base(id)}/profiles/${encodeURIComponent(profileId)}`, { method: "DELETE" }),
  view3d: (id: string) => send<View3d>(`${base(id)}/view3d`, {}),
};

/** The profile as CSV text (the server's ?format=csv answer); an ApiError with the server's
 * message when it refuses the line. */
export async function profileCsv(id: string, line: MapPoint[]): Promise<string> {
  const path = profileCsvPath(id);
  const response = await fetch(path, {
    method: "POST",
    headers: { "Content-Type": "application/json", Accept: "text/csv" },
    body: JSON.stringify({ line }),
  });
  const text = await response.text();
  if (response.ok) return text;
  let body: unknown = null;
  try {
    body = JSON.parse(text);
  } catch {
    body = null;
  }
  throw new ApiError(response.status, detailMessage(body, `${response.status} ${response.statusText} from ${path}`), path);
}
