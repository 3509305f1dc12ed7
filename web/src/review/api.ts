// Calls of the DEM review endpoints, typed by the server's OpenAPI document (generated
// into src/api/schema.d.ts at build time): lengths and heights in metres, map coordinates in
// the DEM's own CRS (metres).
import { ApiError, detailMessage, queryString, request, send } from "../api/client";
import type { PointHeight, Schemas } from "../api/types";

export type MapPoint = [number, number];

export type Dem = Schemas["DemOut"];
export type DemDetail = Schemas["DemDetailOut"];
export type DemTiles = Schemas["DemTilesOut"];
export type Legend = Schemas["LegendOut"];
export type ProfileSample = Schemas["ProfileSampleOut"];
export type ProfileFigures = Schemas["ProfileFiguresOut"];
export type ProfileResult = Schemas["ProfileOut"];
export type SavedProfile = Schemas["SavedProfileOut"];
export type View3d = Schemas["View3dOut"];

const base = (id: string) => `/api/dems/${encodeURIComponent(id)}`;

/** The address of the profile CSV (POST the same body as for the JSON profile). */
export const profileCsvPath = (id: string) => `${base(id)}/profile${queryString({ format: "csv" })}`;

export const demApi = {
  dems: () => request<Dem[]>("/api/dems"),
  dem: (id: string) => request<DemDetail>(base(id)),
  tiles: (id: string) => request<DemTiles>(`${base(id)}/tiles`),
  height: (id: string, lon: number, lat: number) =>
    request<PointHeight>(`${base(id)}/height${queryString({ lon, lat })}`),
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
