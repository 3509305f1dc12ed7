// The image pyramid the server serves (GET /api/products/{id}/tiles): zoom z of 0..Z has
// r = 2**(Z - z) image pixels per tile pixel, and tile (x, y) covers image columns
// [x * 256 * r, (x + 1) * 256 * r) and rows [y * 256 * r, (y + 1) * 256 * r), rows counted
// down from the top. In the viewers image pixel (x, y) sits at map (x, -y), so the OpenLayers
// tile grid has its origin at the image's top-left corner (0, 0) and tile rows grow
// downwards, as the server's do.
import Projection from "ol/proj/Projection";
import TileGrid from "ol/tilegrid/TileGrid";
import type { TileInfo } from "../api/types";
import { imageExtent } from "./window";

/** Image pixels per tile pixel at zoom ``z``. */
export function tileScale(info: TileInfo, z: number): number {
  return 2 ** (info.max_zoom - z);
}

/** The image pixel range [x0, y0, x1, y1) of tile (z, x, y), clipped to the image. */
export function tilePixelBounds(info: TileInfo, z: number, x: number, y: number): [number, number, number, number] {
  const span = info.tile_size * tileScale(info, z);
  return [x * span, y * span, Math.min((x + 1) * span, info.width), Math.min((y + 1) * span, info.height)];
}

/** Number of tile columns and rows at zoom ``z``. */
export function tileCounts(info: TileInfo, z: number): [number, number] {
  const span = info.tile_size * tileScale(info, z);
  return [Math.ceil(info.width / span), Math.ceil(info.height / span)];
}

/** The tile (x, y) at zoom ``z`` holding image point (px, py) (pixel units, y down). */
export function tileAt(info: TileInfo, z: number, px: number, py: number): [number, number] {
  const span = info.tile_size * tileScale(info, z);
  return [Math.floor(px / span), Math.floor(py / span)];
}

/** The URL of one tile, with the contrast stretch when one is given. */
export function tileUrl(info: TileInfo, z: number, x: number, y: number, stretch?: { low: number; high: number }): string {
  const path = info.url.replace("{z}", String(z)).replace("{x}", String(x)).replace("{y}", String(y));
  return stretch ? `${path}?low=${stretch.low}&high=${stretch.high}` : path;
}

/** The OpenLayers tile grid of the pyramid, in the viewer's map coordinates. */
export function imageTileGrid(info: TileInfo): TileGrid {
  return new TileGrid({
    extent: imageExtent(info),
    origin: [0, 0],
    resolutions: info.resolutions,
    tileSize: info.tile_size,
  });
}

/** A pixel projection for one image: units are image pixels, extent [0, -height, width, 0]. */
export function imageProjection(code: string, info: TileInfo): Projection {
  return new Projection({ code, units: "pixels", extent: imageExtent(info) });
}
