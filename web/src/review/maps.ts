// The review maps in the DEM's own map CRS: the DEM's PROJ string registered with proj4 and
// OpenLayers, the server's tile matrix as an OpenLayers tile grid (origin at the DEM's
// top-left corner, rows counted down, as the server counts them), and tile layers of one
// style and layer (dem or reference) that follow the style controls. Every map shares one
// View, so that panning or zooming one moves them all.
import OlMap from "ol/Map";
import View from "ol/View";
import { defaults as defaultControls, ScaleLine } from "ol/control";
import { get as getProjection, type Projection } from "ol/proj";
import { register } from "ol/proj/proj4";
import type BaseLayer from "ol/layer/Base";
import TileLayer from "ol/layer/Tile";
import XYZ from "ol/source/XYZ";
import TileGrid from "ol/tilegrid/TileGrid";
import proj4 from "proj4";
import { queryString } from "../api/client";
import { registerLunarProjections } from "../geo/projections";
import type { DemTiles } from "./api";

export interface Shading {
  style: string;
  azimuth: number;
  elevation: number;
}

/** Register the DEM's CRS (its PROJ string) under a code of its own; the OpenLayers
 * projection, in metres, with the DEM's extent. */
export function demProjection(tiles: DemTiles): Projection {
  registerLunarProjections();
  const code = `OHRC:${hashText(tiles.crs)}`;
  if (!getProjection(code)) {
    proj4.defs(code, tiles.crs);
    register(proj4);
  }
  const projection = getProjection(code)!;
  projection.setExtent(tiles.extent);
  return projection;
}

/** A short stable hash (FNV-1a, hex) of a text: the projection code of a PROJ string. */
export function hashText(text: string): string {
  let hash = 0x811c9dc5;
  for (let i = 0; i < text.length; i += 1) {
    hash ^= text.charCodeAt(i);
    hash = Math.imul(hash, 0x01000193) >>> 0;
  }
  return hash.toString(16).padStart(8, "0");
}

/** The address of tile (z, x, y) of ``layer`` drawn in ``shading``. */
export function demTileUrl(tiles: DemTiles, z: number, x: number, y: number, layer: string, shading: Shading): string {
  const path = tiles.url.replace("{z}", String(z)).replace("{x}", String(x)).replace("{y}", String(y));
  const sun = shading.style === "hillshade" ? { azimuth: shading.azimuth, elevation: shading.elevation } : {};
  return `${path}${queryString({ style: shading.style, ...sun, layer })}`;
}

/** One tile layer of the DEM (``layer`` dem or reference) whose style can change. */
export class DemLayer {
  readonly layer: TileLayer<XYZ>;
  private readonly source: XYZ;
  private shading: Shading;

  constructor(
    private readonly tiles: DemTiles,
    projection: Projection,
    readonly name: string,
    shading: Shading,
  ) {
    this.shading = shading;
    this.source = new XYZ({
      projection,
      tileGrid: new TileGrid({ extent: tiles.extent, origin: tiles.origin, resolutions: tiles.resolutions, tileSize: tiles.tile_size }),
      tileUrlFunction: ([z, x, y]) => demTileUrl(this.tiles, z, x, y, this.name, this.shading),
      interpolate: false,
      wrapX: false,
    });
    this.source.on("tileloaderror", () => this.layer.set("tileErrors", (this.layer.get("tileErrors") ?? 0) + 1));
    this.layer = new TileLayer({ source: this.source, extent: tiles.extent });
  }

  /** Draw the layer in ``shading`` (new tile addresses, the old ones dropped). */
  setShading(shading: Shading): void {
    this.shading = shading;
    this.source.setTileUrlFunction(([z, x, y]) => demTileUrl(this.tiles, z, x, y, this.name, this.shading),
      `${this.name}:${shading.style}:${shading.azimuth}:${shading.elevation}`);
  }
}

/** The View every map shares, fitted to the DEM; zooms in to 1/8 of the finest tile pixel. */
export function sharedView(tiles: DemTiles, projection: Projection): View {
  const finest = tiles.resolutions[tiles.resolutions.length - 1];
  return new View({
    projection,
    extent: tiles.extent,
    constrainOnlyCenter: true,
    maxResolution: tiles.resolutions[0] * 4,
    minResolution: finest / 8,
  });
}

/** A map in ``target`` showing ``layers`` through ``view`` (with a scale bar); the
 * target's data-rendered counts the renders completed with every tile loaded. */
export function reviewMap(target: HTMLElement, view: View, layers: BaseLayer[]): OlMap {
  const map = new OlMap({ target, view, layers, controls: defaultControls({ rotate: false }).extend([new ScaleLine()]) });
  map.on("rendercomplete", () => {
    target.dataset.rendered = String(Number(target.dataset.rendered ?? "0") + 1);
  });
  return map;
}
