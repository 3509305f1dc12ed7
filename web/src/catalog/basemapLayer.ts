// The user basemap (OHRC_BASEMAP, GET /api/footprints/basemap): XYZ tiles in the app's
// geographic grid (server.catalog.basemap: 0..360 E from the left edge, 90 N at the top,
// 2 x 1 tiles at zoom 0), which is the equirectangular map's own grid tile for tile; the
// polar maps reproject its tiles.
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

/** A hidden tile layer of the basemap ``info`` describes. */
export function userBasemapLayer(info: BasemapInfo): TileLayer<XYZ> {
  const source = new XYZ({
    url: info.url,
    projection: olProjection("equirectangular"),
    tileGrid: basemapTileGrid(info.max_zoom, info.tile_size),
    wrapX: false,
    attributions: `Basemap: ${info.name}`,
  });
  return new TileLayer({ source, visible: false, properties: { basemap: info.name } });
}
