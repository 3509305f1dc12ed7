// Lunar map projections of the catalog map (IAU 2015 codes, sphere of radius 1737.4 km):
// equirectangular centred on 180 E so that map x runs from 0 E (left) to 360 E (right),
// and the north and south polar stereographic projections. proj4 does the maths and is
// registered with OpenLayers so that views, graticules and transforms use the same code.
import { get as getProjection, type Projection } from "ol/proj";
import { register } from "ol/proj/proj4";
import proj4, { type Converter } from "proj4";

export const MOON_RADIUS_M = 1737400;

export type MapProjectionName = "equirectangular" | "south" | "north";

interface LunarProjection {
  code: string;
  label: string;
  proj4: string;
  /** Furthest latitude from the centre shown (polar ones), degrees. */
  edgeLatitude?: number;
}

export const LUNAR_PROJECTIONS: Record<MapProjectionName, LunarProjection> = {
  equirectangular: {
    code: "IAU_2015:30115",
    label: "Equirectangular, 0 to 360 E",
    proj4: `+proj=eqc +lat_ts=0 +lat_0=0 +lon_0=180 +x_0=0 +y_0=0 +R=${MOON_RADIUS_M} +units=m +no_defs`,
  },
  south: {
    code: "IAU_2015:30135",
    label: "South polar stereographic",
    proj4: `+proj=stere +lat_0=-90 +lon_0=0 +k=1 +x_0=0 +y_0=0 +R=${MOON_RADIUS_M} +units=m +no_defs`,
    edgeLatitude: -45,
  },
  north: {
    code: "IAU_2015:30130",
    label: "North polar stereographic",
    proj4: `+proj=stere +lat_0=90 +lon_0=0 +k=1 +x_0=0 +y_0=0 +R=${MOON_RADIUS_M} +units=m +no_defs`,
    edgeLatitude: 45,
  },
};

/** Geographic lunar coordinates (degrees on the same sphere): the frame of the API. */
export const LUNAR_GEOGRAPHIC = "IAU_2015:30100";
const GEOGRAPHIC_PROJ4 = `+proj=longlat +R=${MOON_RADIUS_M} +no_defs`;

let registered = false;

/** proj4's own definitions the maps use: EPSG:4326 is the graticule's input (degrees,
 * with no datum shift to the lunar sphere, since these definitions name no datum). */
const EARTH_CODES_KEPT = new Set(["EPSG:4326", "WGS84"]);

/** Define the lunar projections in proj4 and register them with OpenLayers, with their
 * extents (metres) and world extents (degrees); safe to call more than once. OpenLayers
 * makes a transform for every two proj4 definitions, so proj4's 130 terrestrial ones
 * (UTM zones...) are dropped first: they cost half a second and no map here uses them. */
export function registerLunarProjections(): void {
  if (registered) return;
  const defs = proj4.defs as unknown as Record<string, unknown>;
  for (const code of Object.keys(defs)) if (!EARTH_CODES_KEPT.has(code)) delete defs[code];
  proj4.defs(LUNAR_GEOGRAPHIC, GEOGRAPHIC_PROJ4);
  for (const definition of Object.values(LUNAR_PROJECTIONS)) {
    proj4.defs(definition.code, definition.proj4);
  }
  register(proj4);
  const halfCircumference = Math.PI * MOON_RADIUS_M;
  const eqc = getProjection(LUNAR_PROJECTIONS.equirectangular.code)!;
  eqc.setExtent([-halfCircumference, -halfCircumference / 2, halfCircumference, halfCircumference / 2]);
  eqc.setWorldExtent([-180, -90, 180, 90]);
  for (const name of ["south", "north"] as const) {
    const { code, edgeLatitude } = LUNAR_PROJECTIONS[name];
    const half = polarRadius(edgeLatitude!);
    const polar = getProjection(code)!;
    polar.setExtent([-half, -half, half, half]);
    polar.setWorldExtent(name === "south" ? [-180, -90, 180, edgeLatitude!] : [-180, edgeLatitude!, 180, 90]);
  }
  registered = true;
}

/** Distance (m) from the pole to the parallel ``latitude`` in polar stereographic (k=1):
 * 2 R tan((90 - |lat|) / 2). */
export function polarRadius(latitude: number): number {
  return 2 * MOON_RADIUS_M * Math.tan(((90 - Math.abs(latitude)) * Math.PI) / 360);
}

export function olProjection(name: MapProjectionName): Projection {
  registerLunarProjections();
  return getProjection(LUNAR_PROJECTIONS[name].code)!;
}

/** Longitude in 0..360 east. */
export function lon360(lon: number): number {
  const wrapped = lon % 360;
  return wrapped < 0 ? wrapped + 360 : wrapped;
}

const converters = new Map<MapProjectionName, Converter>();

/** The proj4 converter from lunar lon/lat to ``name`` (made once: proj4 parses its
 * definitions at each call that names them). */
export function converter(name: MapProjectionName): Converter {
  let found = converters.get(name);
  if (!found) {
    registerLunarProjections();
    found = proj4(LUNAR_GEOGRAPHIC, LUNAR_PROJECTIONS[name].code);
    converters.set(name, found);
  }
  return found;
}

const RAD = Math.PI / 180;

/** Map coordinates (metres) of a lon/lat point (degrees, longitudes east, any wrap), by the
 * closed forms of the three definitions on the sphere (the tests hold them to proj4's):
 * equirectangular x = R (lon - 180) rad, y = R lat rad; polar stereographic (k = 1)
 * rho = 2 R tan(45 - |lat| / 2), x = rho sin(lon), y = -/+ rho cos(lon) north/south.
 * 10 000 footprints go through here at each load, and proj4 is some 20 times slower. */
export function toMap(name: MapProjectionName, lon: number, lat: number): [number, number] {
  const east = lon360(lon);
  if (name === "equirectangular") return [MOON_RADIUS_M * (east - 180) * RAD, MOON_RADIUS_M * lat * RAD];
  const rho = 2 * MOON_RADIUS_M * Math.tan((45 - (name === "south" ? -lat : lat) / 2) * RAD);
  const sign = name === "south" ? 1 : -1;
  return [rho * Math.sin(east * RAD), sign * rho * Math.cos(east * RAD)];
}

/** Lon/lat (degrees, longitude 0..360 east) of a map point (metres). */
export function fromMap(name: MapProjectionName, x: number, y: number): [number, number] {
  registerLunarProjections();
  return lunarLonLat(LUNAR_PROJECTIONS[name].code, x, y);
}

const inverses = new Map<string, Converter>();

/** Lon/lat (degrees, longitude 0..360 east, on the 1737.4 km sphere) of a point (metres)
 * of the lunar map projection proj4 knows as ``code`` (the converter made once). */
export function lunarLonLat(code: string, x: number, y: number): [number, number] {
  let found = inverses.get(code);
  if (!found) {
    found = proj4(code, LUNAR_GEOGRAPHIC);
    inverses.set(code, found);
  }
  const [lon, lat] = found.forward([x, y]);
  return [lon360(lon), lat];
}

/** A lon/lat ring in map coordinates, flat (x0, y0, x1, y1, ...: what OpenLayers geometries
 * hold); in the equirectangular projection a ring across the 0/360 seam stays in one piece
 * (its x unwrapped past the map edge). */
export function ringToMap(name: MapProjectionName, ring: number[][]): number[] {
  const flat = new Array<number>(2 * ring.length);
  const width = 2 * Math.PI * MOON_RADIUS_M;
  for (let i = 0; i < ring.length; i += 1) {
    const [mapX, y] = toMap(name, ring[i][0], ring[i][1]);
    let x = mapX;
    if (name === "equirectangular" && i > 0) {
      const jump = x - flat[2 * i - 2];
      if (Math.abs(jump) > width / 2) x -= Math.sign(jump) * width;
    }
    flat[2 * i] = x;
    flat[2 * i + 1] = y;
  }
  return flat;
}

/** The projection that suits footprints whose centre latitudes are given: a polar one when
 * every latitude lies beyond 60 degrees on one side, else the equirectangular. */
export function chooseProjection(latitudes: number[]): MapProjectionName {
  if (latitudes.length && latitudes.every((lat) => lat <= -60)) return "south";
  if (latitudes.length && latitudes.every((lat) => lat >= 60)) return "north";
  return "equirectangular";
}

/** Graticule spacings (degrees), decimal so that every label, to formatLongitude's 4
 * decimals, is a distinct short number (OpenLayers' default spacings in minutes and
 * seconds of arc repeat once rounded). */
export const GRATICULE_INTERVALS = [90, 45, 30, 20, 10, 5, 2, 1, 0.5, 0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 0.0005, 0.0002, 0.0001];

/** A longitude as "25.0123° E" (0..360 east), to ``digits`` decimals, trailing zeros
 * dropped (the graticule's finest spacing, 0.0001 degree, needs the default 4). */
export function formatLongitude(lon: number, digits = 4): string {
  return `${Number(lon360(lon).toFixed(digits)) % 360}° E`;
}

/** A latitude as "13.05° S" (or "0°"), to ``digits`` decimals, trailing zeros dropped. */
export function formatLatitude(lat: number, digits = 4): string {
  const rounded = Number(Math.abs(lat).toFixed(digits));
  return rounded === 0 ? "0°" : `${rounded}° ${lat < 0 ? "S" : "N"}`;
}
