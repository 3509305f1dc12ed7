// The footprints of the whole catalog as one OpenLayers layer drawn straight onto a canvas:
// 10 000 footprints as OpenLayers features cost a second to build and index, and these are
// only drawn, coloured, labelled and picked. Rings are kept as one flat array of map
// coordinates; a footprint narrower than DOT_BELOW_PX screen pixels is drawn as a dot at its
// centre (a marker DOT_RADIUS_PX across, outlined, so that it shows at global zoom), one
// wider than LABEL_ABOVE_PX gets its label.
//
// In a browser without a GPU (software canvas) drawing the whole catalog is most of a
// frame's cost, so the canvas is drawn again only when the view, the size or the content
// changed (a frame for a basemap tile that arrived reuses it), and the dots, over every
// ring, are stamped into a pixel buffer from one marker per colour, once per screen pixel
// and colour (dotStamp.ts), instead of filling and stroking thousands of arcs (catalog
// page benchmark, tests/bench/test_bench_catalog_page.py).
import type { FrameState } from "ol/Map";
import Layer from "ol/layer/Layer";
import { dotMarker, type Marker, stampUnder, unpremultiply } from "./dotStamp";

/** Footprints narrower than this many screen pixels are drawn as dots. */
export const DOT_BELOW_PX = 6;
const DOT_RADIUS_PX = 5;
const DOT_OUTLINE_PX = 1.5;
/** Footprints wider than this many screen pixels carry their label, the widest first, at
 * most MAX_LABELS of them and none over another (a label holds a LABEL_CELL_PX cell of the
 * screen): thousands of stacked labels say nothing and cost seconds of text drawing. */
export const LABEL_ABOVE_PX = 90;
export const MAX_LABELS = 60;
const LABEL_CELL_PX = [150, 18];
export const FILL_ALPHA = 0.35;
/** Footprint fill opacity over a basemap, which the fill would otherwise tint. */
export const FILL_ALPHA_OVER_BASEMAP = 0.06;

export interface FootprintGeometry {
  /** Every ring's map coordinates, x0, y0, x1, y1, ..., one ring after another. */
  coordinates: Float64Array;
  /** Where ring i starts in ``coordinates`` (in numbers, not points); n + 1 entries. */
  starts: Int32Array;
  /** Ring i's extent at 4 i .. 4 i + 3: minX, minY, maxX, maxY. */
  boxes: Float64Array;
}

/** The flat geometry of ``rings`` (each flat map coordinates). */
export function footprintGeometry(rings: number[][]): FootprintGeometry {
  const starts = new Int32Array(rings.length + 1);
  rings.forEach((ring, i) => (starts[i + 1] = starts[i] + ring.length));
  const coordinates = new Float64Array(starts[rings.length]);
  const boxes = new Float64Array(4 * rings.length);
  rings.forEach((ring, i) => {
    coordinates.set(ring, starts[i]);
    let [minX, minY, maxX, maxY] = [Infinity, Infinity, -Infinity, -Infinity];
    for (let k = 0; k < ring.length; k += 2) {
      minX = Math.min(minX, ring[k]);
      maxX = Math.max(maxX, ring[k]);
      minY = Math.min(minY, ring[k + 1]);
      maxY = Math.max(maxY, ring[k + 1]);
    }
    boxes.set([minX, minY, maxX, maxY], 4 * i);
  });
  return { coordinates, starts, boxes };
}

/** Whether map point (x, y) lies inside ring i (even-odd rule). */
export function ringContains(geometry: FootprintGeometry, i: number, x: number, y: number): boolean {
  const { coordinates: c, starts } = geometry;
  let inside = false;
  for (let k = starts[i], j = starts[i + 1] - 2; k < starts[i + 1]; j = k, k += 2) {
    if (c[k + 1] > y !== c[j + 1] > y && x < ((c[j] - c[k]) * (y - c[k + 1])) / (c[j + 1] - c[k + 1]) + c[k]) inside = !inside;
  }
  return inside;
}

const boxWidth = (b: Float64Array, i: number) => Math.max(b[4 * i + 2] - b[4 * i], b[4 * i + 3] - b[4 * i + 1]);

/** The dots of one frame: each colour group's screen pixels (``FootprintLayer.drawDots``). */
type Dots = { color: string; pixels: Set<number> }[];

/** Half the side of a dot marker, CSS pixels: the dot and its outline. */
const MARKER_HALF_PX = DOT_RADIUS_PX + 2;

export class FootprintLayer extends Layer {
  private geometry: FootprintGeometry = footprintGeometry([]);
  /** Footprint indices grouped by colour, and each group's colour. */
  private groups: { color: string; members: number[] }[] = [];
  private readonly canvas = document.createElement("canvas");
  private labels: string[] = [];
  private fillAlpha = FILL_ALPHA;
  /** What the canvas shows: the frame's transform, size and pixel ratio, and the content's
   * revision (bumped by every setter); the canvas is drawn again when it differs. */
  private drawn = "";
  private revision = 0;
  private readonly markers = new Map<string, Marker>();
  /** The dots of a frame, stamped in a buffer and drawn over the rings in one go. */
  private readonly dotCanvas = document.createElement("canvas");

  constructor() {
    super({});
    this.canvas.style.cssText = "position: absolute; left: 0; top: 0; width: 100%; height: 100%;";
  }

  /** Draw these footprints in these colours (one per footprint). */
  setFootprints(geometry: FootprintGeometry, colors: string[], labels: string[]): void {
    this.geometry = geometry;
    this.labels = labels;
    this.setColors(colors);
  }

  /** The opacity of the footprints' fill (0..1; outlines and dots stay opaque). */
  setFillAlpha(alpha: number): void {
    this.fillAlpha = alpha;
    this.revision += 1;
    this.changed();
  }

  setColors(colors: string[]): void {
    const byColor = new Map<string, number[]>();
    colors.forEach((color, i) => {
      const members = byColor.get(color);
      if (members) members.push(i);
      else byColor.set(color, [i]);
    });
    this.groups = [...byColor].map(([color, members]) => ({ color, members }));
    this.revision += 1;
    this.changed();
  }

  override render(frameState: FrameState | null): HTMLElement {
    if (!frameState) return this.canvas;
    const [width, height] = frameState.size;
    const ratio = frameState.pixelRatio;
    const shown = [...frameState.coordinateToPixelTransform, width, height, ratio, this.revision].join(",");
    if (shown === this.drawn) return this.canvas;
    this.drawn = shown;
    if (this.canvas.width !== Math.round(width * ratio) || this.canvas.height !== Math.round(height * ratio)) {
      this.canvas.width = Math.round(width * ratio);
      this.canvas.height = Math.round(height * ratio);
    }
    const context = this.canvas.getContext("2d")!;
    context.setTransform(1, 0, 0, 1, 0, 0);
    context.clearRect(0, 0, this.canvas.width, this.canvas.height);
    context.setTransform(ratio, 0, 0, ratio, 0, 0);
    const [a, b, c, d, e, f] = frameState.coordinateToPixelTransform;
    const resolution = frameState.viewState.resolution;
    const [viewMinX, viewMinY, viewMaxX, viewMaxY] = frameState.extent!;
    const { coordinates, starts, boxes } = this.geometry;
    const labelled: number[] = [];
    const stride = width + 2 * MARKER_HALF_PX;
    const dots: Dots = [];
    for (const { color, members } of this.groups) {
      const pixels = new Set<number>();
      dots.push({ color, pixels });
      const rings = new Path2D();
      for (const i of members) {
        if (boxes[4 * i] > viewMaxX || boxes[4 * i + 2] < viewMinX || boxes[4 * i + 1] > viewMaxY || boxes[4 * i + 3] < viewMinY) continue;
        if (boxWidth(boxes, i) / resolution < DOT_BELOW_PX) {
          const x = (boxes[4 * i] + boxes[4 * i + 2]) / 2;
          const y = (boxes[4 * i + 1] + boxes[4 * i + 3]) / 2;
          const column = Math.round(a * x + c * y + e) + MARKER_HALF_PX;
          const row = Math.round(b * x + d * y + f) + MARKER_HALF_PX;
          if (column >= 0 && column < stride && row >= 0 && row < height + 2 * MARKER_HALF_PX) pixels.add(row * stride + column);
          continue;
        }
        for (let k = starts[i]; k < starts[i + 1]; k += 2) {
          const px = a * coordinates[k] + c * coordinates[k + 1] + e;
          const py = b * coordinates[k] + d * coordinates[k + 1] + f;
          if (k === starts[i]) rings.moveTo(px, py);
          else rings.lineTo(px, py);
        }
        rings.closePath();
        if (boxWidth(boxes, i) / resolution > LABEL_ABOVE_PX) labelled.push(i);
      }
      context.fillStyle = color;
      context.strokeStyle = color;
      context.globalAlpha = this.fillAlpha;
      context.fill(rings);
      context.globalAlpha = 1;
      context.lineWidth = 1.4;
      context.stroke(rings);
    }
    this.drawDots(context, dots, stride, ratio);
    this.drawLabels(context, labelled, [a, b, c, d, e, f]);
    return this.canvas;
  }

  /** Each colour's dot marker at each of its pixels (row * ``stride`` + column, CSS
   * pixels, of a dot's centre shifted by MARKER_HALF_PX, so that a marker overlapping the
   * canvas's top or left edge has a place too), over everything drawn so far; stamped in
   * a buffer of the rows the dots reach. */
  private drawDots(context: CanvasRenderingContext2D, dots: Dots, stride: number, ratio: number): void {
    let [first, last] = [Infinity, -Infinity];
    for (const { pixels } of dots) {
      for (const pixel of pixels) [first, last] = [Math.min(first, pixel), Math.max(last, pixel)];
    }
    if (first > last) return;
    const { width, height } = this.canvas;
    const top = Math.max(0, Math.round((Math.floor(first / stride) - 2 * MARKER_HALF_PX) * ratio));
    const bottom = Math.min(height, Math.round((Math.floor(last / stride) + 1) * ratio) + 1);
    if (bottom <= top) return;
    const image = new ImageData(width, bottom - top);
    const words = new Uint32Array(image.data.buffer);
    for (const { color, pixels } of [...dots].reverse()) { // topmost first (stampUnder)
      const key = `${color}@${ratio}`;
      let marker = this.markers.get(key);
      if (!marker) this.markers.set(key, (marker = dotMarker(color, DOT_RADIUS_PX, DOT_OUTLINE_PX, MARKER_HALF_PX, ratio)));
      for (const pixel of [...pixels].reverse()) {
        const row = Math.floor(pixel / stride);
        const left = Math.round((pixel - row * stride - 2 * MARKER_HALF_PX) * ratio);
        stampUnder(words, width, bottom - top, marker, left, Math.round((row - 2 * MARKER_HALF_PX) * ratio) - top);
      }
    }
    unpremultiply(words);
    if (this.dotCanvas.width !== width || this.dotCanvas.height !== image.height) [this.dotCanvas.width, this.dotCanvas.height] = [width, image.height];
    this.dotCanvas.getContext("2d")!.putImageData(image, 0, 0);
    context.setTransform(1, 0, 0, 1, 0, 0);
    context.drawImage(this.dotCanvas, 0, top);
    context.setTransform(ratio, 0, 0, ratio, 0, 0);
  }

  /** The labels of the widest labelled footprints at their box centres (white on a dark
   * halo), each in a screen cell no other label holds. */
  private drawLabels(context: CanvasRenderingContext2D, members: number[], transform: number[]): void {
    const [a, b, c, d, e, f] = transform;
    const { boxes } = this.geometry;
    context.font = "12px system-ui, sans-serif";
    context.textAlign = "center";
    context.textBaseline = "middle";
    context.lineWidth = 3;
    context.strokeStyle = "rgba(0, 0, 0, 0.8)";
    context.fillStyle = "#ffffff";
    const taken = new Set<string>();
    const widest = members.sort((i, j) => boxWidth(boxes, j) - boxWidth(boxes, i));
    for (const i of widest) {
      if (taken.size >= MAX_LABELS) break;
      const x = (boxes[4 * i] + boxes[4 * i + 2]) / 2;
      const y = (boxes[4 * i + 1] + boxes[4 * i + 3]) / 2;
      const [px, py] = [a * x + c * y + e, b * x + d * y + f];
      const cell = `${Math.floor(px / LABEL_CELL_PX[0])},${Math.floor(py / LABEL_CELL_PX[1])}`;
      if (taken.has(cell)) continue;
      taken.add(cell);
      context.strokeText(this.labels[i] ?? "", px, py);
      context.fillText(this.labels[i] ?? "", px, py);
    }
  }

  /** Every footprint drawn at map coordinate (x, y), the last drawn (topmost) first; a dot
   * within ``tolerancePx`` screen pixels counts. */
  hits(x: number, y: number, resolution: number, tolerancePx: number): number[] {
    const { boxes } = this.geometry;
    const found: number[] = [];
    for (let g = this.groups.length - 1; g >= 0; g -= 1) {
      const members = this.groups[g].members;
      for (let m = members.length - 1; m >= 0; m -= 1) {
        const i = members[m];
        if (boxWidth(boxes, i) / resolution < DOT_BELOW_PX) {
          const dx = (boxes[4 * i] + boxes[4 * i + 2]) / 2 - x;
          const dy = (boxes[4 * i + 1] + boxes[4 * i + 3]) / 2 - y;
          if (Math.hypot(dx, dy) / resolution <= DOT_RADIUS_PX + tolerancePx) found.push(i);
        } else if (ringContains(this.geometry, i, x, y)) {
          found.push(i);
        }
      }
    }
    return found;
  }
}
