// A tiled, zoomable viewer of one OHRC image: OpenLayers in a pixel projection (image pixel
// (x, y) at map (x, -y)) over the server's PNG pyramid, with the common footprint outlined,
// the crop window drawn as a rectangle that is dragged to move and by its edges or corners
// to resize, a box drawing mode for a new window, and the image position under the pointer.
import Feature from "ol/Feature";
import OlMap from "ol/Map";
import View from "ol/View";
import type { Geometry } from "ol/geom";
import Point from "ol/geom/Point";
import Polygon, { fromExtent } from "ol/geom/Polygon";
import Draw, { createBox } from "ol/interaction/Draw";
import PointerInteraction from "ol/interaction/Pointer";
import TileLayer from "ol/layer/Tile";
import VectorLayer from "ol/layer/Vector";
import XYZ from "ol/source/XYZ";
import VectorSource from "ol/source/Vector";
import { Fill, Stroke, Style, Text } from "ol/style";
import type { MapBrowserEvent } from "ol";
import type { FeatureLike } from "ol/Feature";
import type { TileInfo } from "../api/types";
import { imageProjection, imageTileGrid, tileUrl } from "./tiles";
import {
  dragWindow,
  extentToWindow,
  handleAt,
  imageExtent,
  imageToMap,
  mapToImage,
  windowToExtent,
  type Handle,
  type Window,
} from "./window";
import type { WindowModel } from "./windowModel";

/** Pixels of screen within which a pointer grabs a window edge. */
const GRAB_PX = 7;

const CURSORS: Record<Handle, string> = {
  move: "move", n: "ns-resize", s: "ns-resize", e: "ew-resize", w: "ew-resize",
  ne: "nesw-resize", sw: "nesw-resize", nw: "nwse-resize", se: "nwse-resize",
};

/** A label drawn on an outline (so that the outlines differ by words as well as colour
 * and dash pattern): at its centre, or inside its upper-left corner. */
const label = (text: string, color: string, placement: "corner" | "centre") => new Text({
  text, font: "600 12px system-ui, sans-serif", fill: new Fill({ color }), stroke: new Stroke({ color: "rgba(0, 0, 0, 0.85)", width: 3 }),
  overflow: true, ...(placement === "corner" ? { textAlign: "left", textBaseline: "top", offsetX: 5, offsetY: 5 } : {}),
});

/** The upper-left corner of a feature's extent, where a "corner" label goes. */
const upperLeft = (feature: FeatureLike) => {
  const [minX, , , maxY] = feature.getGeometry()!.getExtent();
  return new Point([minX, maxY]);
};

/** The outlines' looks, shared with the page's legend (OUTLINES). */
export const OUTLINES = {
  window: { color: "#ffd400", dash: [] as number[], width: 2, text: "crop window" },
  projected: { color: "#ff2d95", dash: [6, 5], width: 1.5, text: "left window through the cameras" },
  overlap: { color: "#4fb3ff", dash: [10, 6], width: 2, text: "common footprint" },
};

const STYLES = {
  window: new Style({ stroke: new Stroke({ color: OUTLINES.window.color, width: OUTLINES.window.width }), fill: new Fill({ color: "rgba(255, 212, 0, 0.05)" }),
    text: label(OUTLINES.window.text, OUTLINES.window.color, "centre") }),
  projected: new Style({ stroke: new Stroke({ color: OUTLINES.projected.color, width: OUTLINES.projected.width, lineDash: OUTLINES.projected.dash }) }),
  overlap: [
    new Style({ stroke: new Stroke({ color: OUTLINES.overlap.color, width: OUTLINES.overlap.width, lineDash: OUTLINES.overlap.dash }), fill: new Fill({ color: "rgba(79, 179, 255, 0.06)" }) }),
    new Style({ geometry: upperLeft, text: label(OUTLINES.overlap.text, OUTLINES.overlap.color, "corner") }),
  ],
};

/** The legend of the outlines: each one's line (colour, dash pattern) and name, as SVG. */
export function outlineLegend(): HTMLElement {
  const entries = Object.entries(OUTLINES).map(([kind, o]) => {
    const svg = document.createElementNS("http://www.w3.org/2000/svg", "svg");
    svg.setAttribute("width", "36");
    svg.setAttribute("height", "10");
    svg.setAttribute("aria-hidden", "true");
    const line = document.createElementNS("http://www.w3.org/2000/svg", "line");
    for (const [name, value] of [["x1", "1"], ["y1", "5"], ["x2", "35"], ["y2", "5"], ["stroke", o.color], ["stroke-width", String(o.width + 1)], ["stroke-dasharray", o.dash.join(" ")]]) {
      line.setAttribute(name, value);
    }
    svg.append(line);
    const entry = document.createElement("span");
    entry.className = "legend-entry";
    entry.dataset.outline = kind;
    entry.append(svg, ` ${o.text}${o.dash.length ? (o.dash[0] > 8 ? " (long dashes)" : " (short dashes)") : " (solid)"}`);
    return entry;
  });
  const legend = document.createElement("div");
  legend.className = "legend";
  legend.id = "outline-legend";
  legend.setAttribute("aria-label", "Legend of the outlines on the images");
  const title = document.createElement("span");
  title.className = "legend-title";
  title.textContent = "Outlines:";
  legend.append(title, ...entries);
  return legend;
}

type Stretch = { low: number; high: number };

export class ImageViewer {
  readonly map: OlMap;
  private readonly tiles: XYZ;
  private readonly shapes = new VectorSource<Feature<Geometry>>({ wrapX: false });
  private readonly windowFeature = new Feature<Polygon>({ kind: "window" });
  private readonly projectedFeature = new Feature<Polygon>({ kind: "projected" });
  private draw: Draw | null = null;
  private readonly edit: PointerInteraction;
  private model: WindowModel | null = null;
  private drag: { handle: Handle; start: Window; from: [number, number] } | null = null;
  private onDrawingChange: (drawing: boolean) => void = () => {};

  constructor(
    readonly target: HTMLElement,
    readonly info: TileInfo,
    code: string,
  ) {
    const projection = imageProjection(code, info);
    this.tiles = new XYZ({
      projection,
      tileGrid: imageTileGrid(info),
      tileUrlFunction: ([z, x, y]) => tileUrl(info, z, x, y),
      interpolate: false,
      wrapX: false,
    });
    this.map = new OlMap({
      target,
      layers: [
        new TileLayer({ source: this.tiles }),
        new VectorLayer({ source: this.shapes, style: (f) => STYLES[f.get("kind") as keyof typeof STYLES] }),
      ],
      view: new View({
        projection,
        extent: imageExtent(info),
        constrainOnlyCenter: true,
        showFullExtent: true,
        maxResolution: info.resolutions[0] * 4,
        minResolution: 1 / 16,
      }),
    });
    this.map.getView().fit(imageExtent(info), { padding: [10, 10, 10, 10] });
    this.edit = new PointerInteraction({
      handleDownEvent: (event) => this.startDrag(event),
      handleDragEvent: (event) => this.continueDrag(event),
      handleUpEvent: () => {
        this.drag = null;
        return false;
      },
    });
    this.map.addInteraction(this.edit);
    this.map.on("pointermove", (event) => {
      if (event.dragging || this.draw) return;
      const handle = this.handleUnder(event.coordinate);
      this.target.style.cursor = handle ? CURSORS[handle] : "";
    });
  }

  /** Call ``listener`` with the image position (x along samples, y along lines, full-image
   * pixels) under the pointer, or null when it is off the image or leaves the map. */
  onPointer(listener: (pixel: [number, number] | null) => void): void {
    this.map.on("pointermove", (event) => {
      if (event.dragging) return;
      const [x, y] = mapToImage(event.coordinate);
      listener(x >= 0 && y >= 0 && x <= this.info.width && y <= this.info.height ? [x, y] : null);
    });
    this.target.addEventListener("pointerleave", () => listener(null));
  }

  /** Contrast stretch of the tiles (DN low..high to 0..255); null: the server's default. */
  setStretch(stretch: Stretch | null): void {
    this.tiles.setTileUrlFunction(([z, x, y]) => tileUrl(this.info, z, x, y, stretch ?? undefined));
  }

  /** Outline a polygon given in image pixel coordinates (x right, y down). */
  showOverlap(points: [number, number][]): void {
    if (points.length < 3) return;
    const [first, last] = [points[0], points[points.length - 1]];
    const closed = first[0] === last[0] && first[1] === last[1];
    const ring = (closed ? points : [...points, first]).map(imageToMap);
    this.shapes.addFeature(new Feature({ geometry: new Polygon([ring]), kind: "overlap" }));
  }

  /** Draw ``model``'s window and let the user edit it on the image. */
  attach(model: WindowModel): void {
    this.model = model;
    this.shapes.addFeature(this.windowFeature);
    this.shapes.addFeature(this.projectedFeature);
    const render = (window: Window | null) => this.windowFeature.setGeometry(window ? fromExtent(windowToExtent(window)) : undefined);
    model.onChange((window) => render(window));
    render(model.window);
  }

  /** Outline a second window (the left window projected through the cameras); null hides. */
  showProjected(window: Window | null): void {
    this.projectedFeature.setGeometry(window ? fromExtent(windowToExtent(window)) : undefined);
  }

  onDrawing(listener: (drawing: boolean) => void): void {
    this.onDrawingChange = listener;
  }

  /** Box drawing mode: the next drag on the image draws a new window. */
  setDrawing(on: boolean): void {
    if (on === (this.draw !== null)) return;
    if (on) {
      this.draw = new Draw({ type: "Circle", geometryFunction: createBox(), freehand: true });
      this.draw.on("drawend", (event) => {
        const window = extentToWindow(event.feature.getGeometry()!.getExtent(), this.info);
        if (window && this.model) this.model.set(window, "map");
        this.setDrawing(false);
      });
      this.map.addInteraction(this.draw);
    } else if (this.draw) {
      this.map.removeInteraction(this.draw);
      this.draw = null;
    }
    this.edit.setActive(!on);
    this.target.classList.toggle("drawing", on);
    this.onDrawingChange(on);
  }

  get drawing(): boolean {
    return this.draw !== null;
  }

  /** Zoom to the window (or the whole image). */
  fitWindow(): void {
    const window = this.model?.window;
    this.map.getView().fit(window ? windowToExtent(window) : imageExtent(this.info), { padding: [30, 30, 30, 30], duration: 200 });
  }

  private handleUnder(coordinate: number[]): Handle | null {
    const window = this.model?.window;
    if (!window) return null;
    const [px, py] = mapToImage(coordinate);
    const resolution = this.map.getView().getResolution() ?? 1;
    return handleAt(window, px, py, GRAB_PX * resolution);
  }

  private startDrag(event: MapBrowserEvent): boolean {
    const handle = this.handleUnder(event.coordinate);
    if (!handle || !this.model?.window) return false;
    this.drag = { handle, start: this.model.window, from: mapToImage(event.coordinate) };
    return true;
  }

  private continueDrag(event: MapBrowserEvent): void {
    if (!this.drag || !this.model) return;
    const [px, py] = mapToImage(event.coordinate);
    const { handle, start, from } = this.drag;
    this.model.set(dragWindow(start, handle, px - from[0], py - from[1], this.info), "map");
  }
}
