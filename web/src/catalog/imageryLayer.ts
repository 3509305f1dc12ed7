// The "product imagery" basemap: each product's own image (the coarsest level of its
// browse pyramid, GET /api/products/{id}/tiles/0/0/0.png) draped on its footprint through
// its camera. The camera gives the image's shape on the ground: a lattice of image
// positions taken to the ground (GET /api/products/{id}/ground-grid), which follows the
// attitude and the line rate along the strip where the four corners' bilinear map cannot.
// The footprint (the label's corners, which the outlines show) gives its place: the
// lattice is moved onto the footprint by the difference of the two corner quads'
// bilinear maps, so the image fills its outline; how far the camera itself puts the image
// from its footprint is kept (``footprintOffsets``) for the tooltip. A product without a
// camera is draped by its corners alone. The image's pixel frame is tied to the map by
// that piecewise bilinear map, registered as an OpenLayers projection, so OpenLayers warps
// it onto the view as it reprojects any image. Only footprints in view and at least
// DRAPE_ABOVE_PX wide are draped, the largest MAX_DRAPED of them: the image of a
// footprint a few pixels wide adds nothing, and each costs two requests.
import type OlMap from "ol/Map";
import LayerGroup from "ol/layer/Group";
import ImageLayer from "ol/layer/Image";
import { addCoordinateTransforms } from "ol/proj";
import Projection from "ol/proj/Projection";
import type ImageWrapper from "ol/Image";
import ImageStatic from "ol/source/ImageStatic";
import { api } from "../api/endpoints";
import type { FootprintProperties, GroundGrid, TileInfo } from "../api/types";
import { olProjection, ringToMap, type MapProjectionName } from "../geo/projections";
import type { FootprintGeometry } from "./footprintLayer";

export const DRAPE_ABOVE_PX = 24;
export const MAX_DRAPED = 40;
export const LATTICE_SIZE = 9;

type Quad = [number, number][];

/** Map points of an image's lattice: ``size`` x ``size`` (x, y) pairs, row by row (rows
 * down the lines, columns along the samples, both from one image edge to the other). */
export interface Lattice {
  size: number;
  points: Float64Array;
}

/** The map point at image fraction (u, v) (u along samples, v down the lines) of a quad
 * of map corners in image order (upper-left, upper-right, lower-right, lower-left). */
export function bilinear(quad: Quad, u: number, v: number): [number, number] {
  const [a, b, c, d] = quad;
  const x = (1 - u) * (1 - v) * a[0] + u * (1 - v) * b[0] + u * v * c[0] + (1 - u) * v * d[0];
  const y = (1 - u) * (1 - v) * a[1] + u * (1 - v) * b[1] + u * v * c[1] + (1 - u) * v * d[1];
  return [x, y];
}

/** The image fraction (u, v) of map point (x, y): the inverse of ``bilinear`` by Newton's
 * method from the quad's centre (converges in a few steps on a convex quad). */
export function inverseBilinear(quad: Quad, x: number, y: number): [number, number] {
  const [a, b, c, d] = quad;
  let [u, v] = [0.5, 0.5];
  for (let step = 0; step < 12; step += 1) {
    const [px, py] = bilinear(quad, u, v);
    const [ex, ey] = [px - x, py - y];
    // Partial derivatives of the bilinear map.
    const dxu = (1 - v) * (b[0] - a[0]) + v * (c[0] - d[0]);
    const dyu = (1 - v) * (b[1] - a[1]) + v * (c[1] - d[1]);
    const dxv = (1 - u) * (d[0] - a[0]) + u * (c[0] - b[0]);
    const dyv = (1 - u) * (d[1] - a[1]) + u * (c[1] - b[1]);
    const det = dxu * dyv - dxv * dyu;
    if (det === 0) break;
    const du = (ex * dyv - ey * dxv) / det;
    const dv = (ey * dxu - ex * dyu) / det;
    u -= du;
    v -= dv;
    if (Math.abs(du) + Math.abs(dv) < 1e-12) break;
  }
  return [u, v];
}

/** The lattice moved onto the footprint: each point shifted by the footprint quad's
 * bilinear point minus the lattice's own corner quad's, at its image fraction. */
export function registered(lattice: Lattice, footprint: Quad): Lattice {
  const { size, points } = lattice;
  const own = cornerQuad(lattice);
  const moved = new Float64Array(points.length);
  for (let r = 0; r < size; r += 1) {
    for (let c = 0; c < size; c += 1) {
      const [u, v] = [c / (size - 1), r / (size - 1)];
      const [fx, fy] = bilinear(footprint, u, v);
      const [ox, oy] = bilinear(own, u, v);
      const k = 2 * (r * size + c);
      moved[k] = points[k] + fx - ox;
      moved[k + 1] = points[k + 1] + fy - oy;
    }
  }
  return { size, points: moved };
}

/** The lattice cell holding image fraction (u, v) (clamped to the image) and the
 * fraction within it. */
function cellOf(size: number, u: number, v: number): [number, number, number, number] {
  const cells = size - 1;
  const c = Math.min(cells - 1, Math.max(0, Math.floor(u * cells)));
  const r = Math.min(cells - 1, Math.max(0, Math.floor(v * cells)));
  return [r, c, u * cells - c, v * cells - r];
}

function pointAt(lattice: Lattice, r: number, c: number): [number, number] {
  const k = 2 * (r * lattice.size + c);
  return [lattice.points[k], lattice.points[k + 1]];
}

/** The quad of lattice cell (r, c), or of rows r..r2 and columns c..c2, in image order. */
function cellQuad(lattice: Lattice, r: number, c: number, r2 = r + 1, c2 = c + 1): Quad {
  return [pointAt(lattice, r, c), pointAt(lattice, r, c2), pointAt(lattice, r2, c2), pointAt(lattice, r2, c)];
}

/** The lattice's outer corners: upper-left, upper-right, lower-right, lower-left. */
function cornerQuad(lattice: Lattice): Quad {
  return cellQuad(lattice, 0, 0, lattice.size - 1, lattice.size - 1);
}

/** The map point at image fraction (u, v): bilinear in the lattice cell holding it. */
export function latticePoint(lattice: Lattice, u: number, v: number): [number, number] {
  const [r, c, s, t] = cellOf(lattice.size, u, v);
  return bilinear(cellQuad(lattice, r, c), s, t);
}

/** The image fraction (u, v) of map point (x, y): the inverse of ``latticePoint`` by
 * Newton's method from the inverse of the lattice's corner quad, each step in the cell
 * of the current estimate. */
export function inverseLattice(lattice: Lattice, x: number, y: number): [number, number] {
  const cells = lattice.size - 1;
  let [u, v] = inverseBilinear(cornerQuad(lattice), x, y);
  for (let step = 0; step < 12; step += 1) {
    const [r, c] = cellOf(lattice.size, u, v);
    const [s, t] = inverseBilinear(cellQuad(lattice, r, c), x, y);
    const [nu, nv] = [(c + s) / cells, (r + t) / cells];
    const moved = Math.abs(nu - u) + Math.abs(nv - v);
    [u, v] = [nu, nv];
    if (moved < 1e-12) break;
  }
  return [u, v];
}

interface Draped {
  id: string;
  layer: ImageLayer<ImageStatic>;
}

export class ImageryLayer {
  readonly group = new LayerGroup({ visible: false });
  private readonly info = new Map<string, Promise<TileInfo | null>>();
  private readonly grids = new Map<string, Promise<GroundGrid | null>>();
  /** Metres from each draped product's footprint to where its camera puts the image. */
  readonly footprintOffsets = new Map<string, number>();
  private draped: Draped[] = [];
  private projection: MapProjectionName | null = null;

  setVisible(visible: boolean): void {
    this.group.setVisible(visible);
  }

  get visible(): boolean {
    return this.group.getVisible();
  }

  /** Drape the footprints in view (after a move, a new projection or new footprints). */
  update(map: OlMap, projection: MapProjectionName, footprints: { props: FootprintProperties; ring: number[][] }[], geometry: FootprintGeometry): void {
    if (projection !== this.projection) this.clear();
    this.projection = projection;
    if (!this.visible) return;
    const view = map.getView();
    const resolution = view.getResolution();
    const size = map.getSize();
    if (!resolution || !size) return;
    const [minX, minY, maxX, maxY] = view.calculateExtent(size);
    const { boxes } = geometry;
    const wanted = footprints.map((f, i) => ({ f, i, width: Math.max(boxes[4 * i + 2] - boxes[4 * i], boxes[4 * i + 3] - boxes[4 * i + 1]) / resolution }))
      .filter(({ i, width, f }) => width >= DRAPE_ABOVE_PX && f.ring.length >= 4
        && boxes[4 * i] <= maxX && boxes[4 * i + 2] >= minX && boxes[4 * i + 1] <= maxY && boxes[4 * i + 3] >= minY)
      .sort((p, q) => q.width - p.width)
      .slice(0, MAX_DRAPED);
    const keep = new Set(wanted.map(({ f }) => f.props.id));
    for (const entry of this.draped.filter((d) => !keep.has(d.id))) this.group.getLayers().remove(entry.layer);
    this.draped = this.draped.filter((d) => keep.has(d.id));
    for (const { f } of wanted) {
      if (!this.draped.some((d) => d.id === f.props.id)) void this.drape(f.props.id, f.ring, projection);
    }
  }

  private clear(): void {
    this.group.getLayers().clear();
    this.draped = [];
  }

  private tileInfo(id: string): Promise<TileInfo | null> {
    let info = this.info.get(id);
    if (!info) {
      info = api.tiles(id).catch(() => null);  // a product without an image is not draped
      this.info.set(id, info);
    }
    return info;
  }

  private groundGrid(id: string): Promise<GroundGrid | null> {
    let grid = this.grids.get(id);
    if (!grid) {
      grid = api.groundGrid(id, LATTICE_SIZE).catch(() => null);  // no camera: the corners
      this.grids.set(id, grid);
    }
    return grid;
  }

  private async drape(id: string, ring: number[][], projection: MapProjectionName): Promise<void> {
    const [info, grid] = await Promise.all([this.tileInfo(id), this.groundGrid(id)]);
    if (!info || projection !== this.projection || this.draped.some((d) => d.id === id)) return;
    const flat = ringToMap(projection, ring.slice(0, 4));
    const quad: Quad = [0, 1, 2, 3].map((k) => [flat[2 * k], flat[2 * k + 1]] as [number, number]);
    const lattice = grid
      ? registered({ size: grid.size, points: Float64Array.from(ringToMap(projection, grid.lonlat.flat())) }, quad)
      : { size: 2, points: Float64Array.from([...quad[0], ...quad[1], ...quad[3], ...quad[2]]) };
    if (grid?.footprint_offset_m != null) this.footprintOffsets.set(id, grid.footprint_offset_m);
    const [width, height] = [info.width, info.height];
    const pixels = new Projection({ code: `browse:${id}:${projection}`, units: "pixels", extent: [0, -height, width, 0] });
    addCoordinateTransforms(pixels, olProjection(projection),
      ([x, y]) => latticePoint(lattice, x / width, -y / height),
      ([x, y]) => {
        const [u, v] = inverseLattice(lattice, x, y);
        return [u * width, -v * height];
      });
    const scale = info.resolutions[0];
    const source = new ImageStatic({
      url: info.url.replace("{z}", "0").replace("{x}", "0").replace("{y}", "0"),
      projection: pixels,
      imageExtent: [0, -height, width, 0],
      interpolate: true,
      imageLoadFunction: (image: ImageWrapper, src: string) => cropped(image, src, Math.ceil(width / scale), Math.ceil(height / scale)),
    });
    const layer = new ImageLayer({ source, opacity: 0.95, properties: { product: id } });
    this.draped.push({ id, layer });
    this.group.getLayers().push(layer);
  }

  /** The ids of the products draped now. */
  get drapedIds(): string[] {
    return this.draped.map((d) => d.id);
  }
}

/** Load the pyramid tile ``src`` and keep its top-left ``width`` x ``height`` pixels (the
 * image; the rest of the tile is transparent padding). */
function cropped(image: ImageWrapper, src: string, width: number, height: number): void {
  const tile = new Image();
  tile.onload = () => {
    const canvas = document.createElement("canvas");
    canvas.width = Math.max(1, width);
    canvas.height = Math.max(1, height);
    canvas.getContext("2d")!.drawImage(tile, 0, 0);
    (image.getImage() as HTMLImageElement).src = canvas.toDataURL();
  };
  tile.onerror = () => ((image.getImage() as HTMLImageElement).src = src);
  tile.src = src;
}
