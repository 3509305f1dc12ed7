// The catalog map: every product footprint in a lunar projection with a graticule,
// coloured by an attribute (footprints smaller than a few screen pixels drawn as dots),
// labelled when large enough, with a tooltip under the pointer and a chooser when a click
// falls on several; the selected product and pair highlighted, a region drawn as a box, a
// site marked, the products' own images draped on their footprints (imageryLayer.ts), and
// the pointer's longitude and latitude read out (with the height there, geo/readout.ts).
import Feature from "ol/Feature";
import OlMap from "ol/Map";
import Overlay from "ol/Overlay";
import View from "ol/View";
import { defaults as defaultControls, ScaleLine } from "ol/control";
import type { Geometry } from "ol/geom";
import Point from "ol/geom/Point";
import Polygon from "ol/geom/Polygon";
import Draw, { createBox } from "ol/interaction/Draw";
import Graticule from "ol/layer/Graticule";
import type TileLayer from "ol/layer/Tile";
import type XYZ from "ol/source/XYZ";
import VectorLayer from "ol/layer/Vector";
import VectorSource from "ol/source/Vector";
import { Fill, RegularShape, Stroke, Style } from "ol/style";
import type { FootprintCollection, FootprintProperties, GeoJsonPolygon } from "../api/types";
import { type CursorReadout, trackPointer } from "../geo/readout";
import { boxOfMapExtent, boxOutline, type LonLatBox } from "../geo/region";
import {
  formatLatitude,
  formatLongitude,
  GRATICULE_INTERVALS,
  fromMap,
  olProjection,
  ringToMap,
  toMap,
  type MapProjectionName,
} from "../geo/projections";
import { h } from "../ui/dom";
import { utc } from "../ui/format";
import { FILL_ALPHA, FILL_ALPHA_OVER_BASEMAP, FootprintLayer, footprintGeometry, type FootprintGeometry } from "./footprintLayer";
import { ImageryLayer } from "./imageryLayer";
import { shortId } from "./pairTable";

/** Screen pixels around the pointer within which a click picks a footprint's dot. */
const PICK_TOLERANCE_PX = 4;

/** The basemaps the map can show under the footprints. */
export type Basemap = "" | "imagery" | "user";

export interface ViewState {
  lon: number;
  lat: number;
  /** Metres per screen pixel. */
  resolution: number;
}

export interface Footprint {
  props: FootprintProperties;
  ring: number[][];
}

/** A one-ring polygon from flat map coordinates. */
const flatPolygon = (flat: number[]) => new Polygon(flat, "XY", [flat.length]);

/** Mean latitude of a footprint ring's corners, degrees. */
export function meanLatitude(ring: number[][]): number {
  return ring.length ? ring.reduce((sum, [, lat]) => sum + lat, 0) / ring.length : 0;
}

const HIGHLIGHT = {
  product: new Style({ stroke: new Stroke({ color: "#ff2d95", width: 3 }), fill: new Fill({ color: "rgba(255, 45, 149, 0.15)" }) }),
  pair: new Style({ stroke: new Stroke({ color: "#ffd400", width: 2.5, lineDash: [6, 4] }) }),
  common: new Style({ stroke: new Stroke({ color: "#ffffff", width: 2 }), fill: new Fill({ color: "rgba(255, 255, 255, 0.25)" }) }),
  region: new Style({ stroke: new Stroke({ color: "#00e5ff", width: 2, lineDash: [8, 6] }), fill: new Fill({ color: "rgba(0, 229, 255, 0.08)" }) }),
  site: new Style({ image: new RegularShape({ points: 4, radius: 10, radius2: 0, angle: Math.PI / 4, stroke: new Stroke({ color: "#00e5ff", width: 3 }) }) }),
};


/** One footprint's tooltip: its short id, acquisition time, level and sun elevation; with
 * ``cameraOffsetM`` (its image draped), how far its camera puts the image from it. */
export function footprintTooltip(props: FootprintProperties, cameraOffsetM?: number): string {
  const sun = props.sun_elevation_deg === null ? "" : `, sun ${props.sun_elevation_deg.toFixed(1)}° high`;
  const camera = cameraOffsetM === undefined ? "" : `\nits camera puts the image ${cameraOffsetM.toFixed(0)} m off this outline`;
  return `${props.id}\n${utc(props.start_utc)}, ${props.processing_level}${sun}${camera}`;
}

/** An OpenLayers map that can draw a frame and ask for its tiles at once: OpenLayers asks
 * in a task it queues after each frame, which the browser may run only after the next
 * frame. */
class CatalogOlMap extends OlMap {
  renderNowWithTiles(): void {
    this.renderSync();
    this.handlePostRender();
  }
}

export class FootprintMap {
  readonly map: CatalogOlMap;
  private projectionName: MapProjectionName;
  private footprints: Footprint[] = [];
  private colors: string[] = [];
  private geometry: FootprintGeometry = footprintGeometry([]);
  private readonly highlight = new VectorSource<Feature<Geometry>>({ wrapX: false });
  private readonly regionSource = new VectorSource<Feature<Geometry>>({ wrapX: false });
  private readonly layer = new FootprintLayer();
  private graticule: Graticule;
  private draw: Draw | null = null;
  private selectedId: string | null = null;
  private pairRings: { left?: GeoJsonPolygon | null; right?: GeoJsonPolygon | null; common?: GeoJsonPolygon | null } = {};
  private region: LonLatBox | null = null;
  private site: [number, number] | null = null;
  readonly imagery = new ImageryLayer();
  private userBasemap: TileLayer<XYZ> | null = null;
  private readonly tooltip = h("div", { class: "map-tooltip", role: "tooltip", id: "map-tooltip" });
  private readonly chooser = h("div", { class: "map-chooser", id: "map-chooser", role: "dialog", "aria-label": "Footprints under the click" });
  private readonly tooltipOverlay = new Overlay({ element: this.tooltip, offset: [14, 14], stopEvent: false });
  private readonly chooserOverlay = new Overlay({ element: this.chooser, offset: [6, 6], stopEvent: true });

  constructor(target: HTMLElement, projection: MapProjectionName, private readonly onSelect: (id: string | null) => void,
    readout: CursorReadout<[number, number]>) {
    this.projectionName = projection;
    this.graticule = this.makeGraticule();
    this.map = new CatalogOlMap({
      target,
      overlays: [this.tooltipOverlay, this.chooserOverlay],
      layers: [
        this.imagery.group,
        this.graticule,
        this.layer,
        new VectorLayer({ source: this.regionSource, style: HIGHLIGHT.region }),
        new VectorLayer({ source: this.highlight, style: (f) => HIGHLIGHT[f.get("kind") as keyof typeof HIGHLIGHT] }),
      ],
      controls: defaultControls().extend([new ScaleLine({ units: "metric" })]),
      view: this.makeView(),
    });
    this.fit();
    this.map.on("singleclick", (event) => {
      if (this.draw) return;
      const hits = this.hitsAt(event.coordinate);
      if (hits.length > 1) this.choose(hits.map((i) => this.footprints[i].props), event.coordinate);
      else {
        this.closeChooser();
        onSelect(hits.length ? this.footprints[hits[0]].props.id : null);
      }
    });
    this.map.on("pointermove", (event) => {
      const hits = event.dragging ? [] : this.hitsAt(event.coordinate);
      this.tooltip.textContent = hits.length
        ? this.tooltipOf(this.footprints[hits[0]].props) + (hits.length > 1 ? `\n(+${hits.length - 1} more under the pointer: click to choose)` : "")
        : "";
      this.tooltipOverlay.setPosition(hits.length ? event.coordinate : undefined);
    });
    trackPointer(this.map, readout, (x, y) => fromMap(this.projectionName, x, y)); // after the hit test
    target.addEventListener("pointerleave", () => this.tooltipOverlay.setPosition(undefined));
    this.map.on("moveend", () => this.imagery.update(this.map, this.projectionName, this.footprints, this.geometry));
  }

  private hitsAt(coordinate: number[]): number[] {
    return this.layer.hits(coordinate[0], coordinate[1], this.map.getView().getResolution() ?? 1, PICK_TOLERANCE_PX);
  }

  /** A list of ``choices`` at ``coordinate``: clicking one selects it. */
  choose(choices: FootprintProperties[], coordinate?: number[]): void {
    const close = h("button", { type: "button", class: "close", "aria-label": "Close the list" }, "×");
    close.addEventListener("click", () => this.closeChooser());
    const buttons = choices.map((props) => {
      const button = h("button", { type: "button", "data-product": props.id, title: footprintTooltip(props) },
        shortId(props.id), h("span", { class: "note" }, ` ${props.processing_level}`));
      button.addEventListener("click", () => {
        this.closeChooser();
        this.onSelect(props.id);
        if (!coordinate) this.fit([props.id]);
      });
      return h("li", {}, button);
    });
    this.chooser.replaceChildren(h("div", { class: "chooser-head" }, `${choices.length} footprints here: choose one`, close), h("ul", {}, ...buttons));
    this.chooserOverlay.setPosition(coordinate ?? this.map.getView().getCenter());
    buttons[0]?.querySelector("button")?.focus();
  }

  closeChooser(): void {
    this.chooserOverlay.setPosition(undefined);
  }

  get projection(): MapProjectionName {
    return this.projectionName;
  }

  get footprintCount(): number {
    return this.footprints.length;
  }

  private makeView(): View {
    const projection = olProjection(this.projectionName);
    return new View({ projection, extent: projection.getExtent(), showFullExtent: true, constrainOnlyCenter: true });
  }

  private makeGraticule(): Graticule {
    return new Graticule({
      strokeStyle: new Stroke({ color: "rgba(200, 210, 230, 0.45)", width: 1, lineDash: [2, 4] }),
      showLabels: true,
      wrapX: false,
      intervals: GRATICULE_INTERVALS,
      targetSize: 120,
      lonLabelPosition: 0.02,
      latLabelPosition: 0.98,
      lonLabelFormatter: formatLongitude,
      latLabelFormatter: formatLatitude,
    });
  }

  /** Show every footprint of the collection (features without geometry are skipped). */
  setFootprints(collection: FootprintCollection): void {
    this.footprints = collection.features
      .filter((feature) => feature.geometry && feature.geometry.coordinates[0]?.length)
      .map((feature) => ({ props: feature.properties, ring: feature.geometry!.coordinates[0] }));
    this.rebuildFeatures();
  }

  get properties(): FootprintProperties[] {
    return this.footprints.map((f) => f.props);
  }

  setColors(colors: string[]): void {
    this.colors = colors;
    this.layer.setColors(colors);
  }

  /** Project every footprint; those outside the projection's world extent (the far
   * hemisphere of a polar projection, where stereographic rings blow up) get no ring. */
  private rebuildFeatures(): void {
    const [, latMin, , latMax] = olProjection(this.projectionName).getWorldExtent()!;
    this.geometry = footprintGeometry(this.footprints.map((f) => {
      const lat = meanLatitude(f.ring);
      return lat >= latMin && lat <= latMax ? ringToMap(this.projectionName, f.ring) : [];
    }));
    this.layer.setFootprints(this.geometry, this.colors, this.footprints.map((f) => shortId(f.props.id)));
    this.imagery.update(this.map, this.projectionName, this.footprints, this.geometry);
    this.refreshHighlight();
    this.showRegion(this.region);
  }

  /** Switch projection, keeping the view's centre and scale. */
  setProjection(name: MapProjectionName): void {
    if (name === this.projectionName) return;
    const state = this.viewState();
    this.projectionName = name;
    this.map.setView(this.makeView());
    this.map.removeLayer(this.graticule);
    this.graticule = this.makeGraticule();
    this.map.getLayers().insertAt(0, this.graticule);
    this.rebuildFeatures();
    const [, latMin, , latMax] = olProjection(name).getWorldExtent()!;
    const shown = (lat: number) => lat >= latMin && lat <= latMax;
    if (state && shown(state.lat)) this.setViewState(state);
    else this.fit(this.footprints.filter((f) => shown(meanLatitude(f.ring))).map((f) => f.props.id));
  }

  viewState(): ViewState | null {
    const view = this.map.getView();
    const centre = view.getCenter();
    const resolution = view.getResolution();
    if (!centre || !resolution) return null;
    const [lon, lat] = fromMap(this.projectionName, centre[0], centre[1]);
    return { lon, lat, resolution };
  }

  setViewState(state: ViewState): void {
    const view = this.map.getView();
    view.setCenter(toMap(this.projectionName, state.lon, state.lat));
    view.setResolution(state.resolution);
  }

  /** Fit the view to every footprint (or to the footprints of ``ids``). */
  fit(ids?: string[]): void {
    const wanted = ids ? new Set(ids) : null;
    const boxes = this.geometry.boxes;
    const extent = [Infinity, Infinity, -Infinity, -Infinity];
    this.footprints.forEach((footprint, i) => {
      if (wanted && !wanted.has(footprint.props.id)) return;
      for (let k = 0; k < 2; k += 1) {
        extent[k] = Math.min(extent[k], boxes[4 * i + k]);
        extent[k + 2] = Math.max(extent[k + 2], boxes[4 * i + k + 2]);
      }
    });
    const view = this.map.getView();
    if (extent[0] > extent[2]) view.fit(olProjection(this.projectionName).getExtent()!);
    else view.fit(extent, { padding: [40, 40, 40, 40], maxZoom: 22 });
  }

  select(id: string | null): void {
    this.selectedId = id;
    this.refreshHighlight();
  }

  /** Outline the two footprints of a pair and their common footprint (null clears). */
  showPair(left: string | null, right: string | null, common: GeoJsonPolygon | null): void {
    const ring = (id: string | null) => {
      const footprint = this.footprints.find((f) => f.props.id === id);
      return footprint ? ({ type: "Polygon", coordinates: [footprint.ring] } as GeoJsonPolygon) : null;
    };
    this.pairRings = { left: ring(left), right: ring(right), common };
    this.refreshHighlight();
  }

  private refreshHighlight(): void {
    this.highlight.clear(true);
    const add = (polygon: GeoJsonPolygon | null | undefined, kind: keyof typeof HIGHLIGHT) => {
      if (!polygon?.coordinates[0]?.length) return;
      this.highlight.addFeature(new Feature({ geometry: flatPolygon(ringToMap(this.projectionName, polygon.coordinates[0])), kind }));
    };
    add(this.pairRings.left, "pair");
    add(this.pairRings.right, "pair");
    add(this.pairRings.common, "common");
    const selected = this.footprints.find((f) => f.props.id === this.selectedId);
    if (selected) add({ type: "Polygon", coordinates: [selected.ring] }, "product");
    if (this.site) this.highlight.addFeature(new Feature({ geometry: new Point(toMap(this.projectionName, ...this.site)), kind: "site" }));
  }

  private tooltipOf(props: FootprintProperties): string {
    const offset = this.imagery.visible ? this.imagery.footprintOffsets.get(props.id) : undefined;
    return footprintTooltip(props, offset);
  }

  /** Show one basemap: none, the product imagery, or the user's basemap (if added). */
  setBasemap(kind: Basemap): void {
    this.imagery.setVisible(kind === "imagery");
    this.userBasemap?.setVisible(kind === "user");
    this.layer.setFillAlpha(kind ? FILL_ALPHA_OVER_BASEMAP : FILL_ALPHA);
    this.imagery.update(this.map, this.projectionName, this.footprints, this.geometry);
  }

  /** Resolves after the next frame with every tile of its view loaded (the frame already
   * due, if one is: none is added). */
  complete(): Promise<void> {
    return new Promise((resolve) => {
      this.map.once("rendercomplete", () => resolve());
      this.map.render();
    });
  }

  /** With the user's basemap shown, draw the frame now and ask for its basemap tiles at
   * once, instead of in the next frame's task (catalog page benchmark: one frame fewer
   * before the view is complete). */
  basemapTilesFirst(): void {
    if (this.userBasemap?.getVisible()) this.map.renderNowWithTiles();
  }

  /** Add the user's basemap (hidden until chosen) under every other layer. */
  addUserBasemap(layer: TileLayer<XYZ>): void {
    this.userBasemap = layer;
    this.map.getLayers().insertAt(0, layer);
  }

  /** Mark a site (lon, lat degrees; null clears it). */
  showSite(site: [number, number] | null): void {
    this.site = site;
    this.refreshHighlight();
  }

  /** Centre the view on (lon, lat) degrees at ``resolution`` metres per pixel. */
  goTo(lon: number, lat: number, resolution: number): void {
    this.setViewState({ lon, lat, resolution });
  }

  /** Show a region box (null hides it). */
  showRegion(box: LonLatBox | null): void {
    this.region = box;
    this.regionSource.clear(true);
    if (box) this.regionSource.addFeature(new Feature(flatPolygon(boxOutline(this.projectionName, box))));
  }

  /** Let the user drag a box on the map; ``done`` receives its lon/lat box. */
  drawRegion(done: (box: LonLatBox) => void): void {
    this.stopDrawing();
    const draw = new Draw({ type: "Circle", geometryFunction: createBox(), freehand: true, source: undefined });
    draw.on("drawend", (event) => {
      const extent = event.feature.getGeometry()!.getExtent();
      this.stopDrawing();
      done(boxOfMapExtent(this.projectionName, extent));
    });
    this.draw = draw;
    this.map.addInteraction(draw);
  }

  stopDrawing(): void {
    if (this.draw) this.map.removeInteraction(this.draw);
    this.draw = null;
  }

  get drawing(): boolean {
    return this.draw !== null;
  }
}
