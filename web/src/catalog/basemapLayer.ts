// The user basemap (OHRC_BASEMAP, GET /api/footprints/basemap): tiles in the app's
// geographic grid (server.catalog.basemap: 0..360 E from the left edge, 90 N at the top,
// 2 x 1 tiles at zoom 0), which is the equirectangular map's own grid tile for tile; the
// polar maps reproject its tiles. An XYZ or GeoTIFF basemap is addressed in that grid, a
// WMTS one (REST or KVP template) by TileMatrix, TileRow and a TileCol counted from its
// own left edge (180 W for InspireCRS84Quad).
import TileLayer from "ol/layer/Tile";
import XYZ from "ol/source/XYZ";
import TileGrid from "ol/tilegrid/TileGrid";
import type { Schemas } from "../api/types";
import { MOON_RADIUS_M, olProjection } from "../geo/projections";

export type BasemapInfo = Schemas["BasemapOut"];

/** The tile grid of the basemap in the equirectangular map's metres: zoom z has
 * 2**(z + 1) x 2**z tiles over the map's extent. */
export function basemapTileGrid(maxZoom: number, tileSize: number): TileGrid {
  const half = Math.PI * MOON_RADIUS_M;
  const resolutions = Array.from({ length: maxZoom + 1 }, (_, z) => (2 * half) / (tileSize * 2 ** (z + 1)));
  return new TileGrid({ extent: [-half, -half / 2, half, half / 2], origin: [-half, half / 2], resolutions, tileSize });
}

/** The address of tile (z, x, y) of the app's grid (columns from 0 E) in the basemap's
 * template: {z}, {x}, {y}, or WMTS's {TileMatrix}, {TileRow}, {TileCol}, the column
 * counted from the basemap's ``lon_origin`` (degrees east). */
export function basemapTileUrl(info: BasemapInfo, z: number, x: number, y: number): string {
  const columns = 2 ** (z + 1);
  const shift = Math.round((-info.lon_origin / 360) * columns);
  const column = String((((x + shift) % columns) + columns) % columns);
  const keys: Record<string, string> = info.kind === "wmts"
    ? { "{TileMatrix}": String(z), "{TileRow}": String(y), "{TileCol}": column }
    : { "{z}": String(z), "{x}": column, "{y}": String(y) };
  return Object.entries(keys).reduce((url, [key, value]) => url.replaceAll(key, value), info.url);
}

/** A hidden tile layer of the basemap ``info`` describes. Its tiles appear at once, without
 * OpenLayers' 250 ms fade-in: each faded frame redraws the whole map, 10 000 footprints
 * included (measured with the catalog page benchmark: 6 frames until the first view is
 * complete with the fade, 4 without). */
export function userBasemapLayer(info: BasemapInfo): TileLayer<XYZ> {
  const source = new XYZ({
    tileUrlFunction: ([z, x, y]) => basemapTileUrl(info, z, x, y),
    projection: olProjection("equirectangular"),
    tileGrid: basemapTileGrid(info.max_zoom, info.tile_size),
    wrapX: false,
    attributions: `Basemap: ${info.name}`,
    transition: 0,
  });
  return new TileLayer({ source, visible: false, properties: { basemap: info.name } });
}
