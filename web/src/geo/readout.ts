// The live readout under the pointer on every map: what the page knows at once (the
// pointer's lon/lat, or its image position) is written immediately, and the server's
// heights for the point (m above the 1737.4 km sphere; for an image also its ground
// lon/lat) once the pointer has rested REST_MS there. One request is in flight at a
// time: points met meanwhile wait for it, and only the latest of them is asked next, so
// moving the mouse does not flood the server.
import type OlMap from "ol/Map";
import Control from "ol/control/Control";
import type { PointHeight } from "../api/types";
import { errorText, h } from "../ui/dom";
import { formatLatitude, formatLongitude } from "./projections";

/** Milliseconds the pointer rests on a point before its heights are asked. */
export const REST_MS = 100;

/** Asks ``ask`` for the latest point once the pointer rests, one request at a time, and
 * hands ``answer`` the result of a point the pointer is still on (never a stale one). */
export class RestingRequests<P, A> {
  private timer: ReturnType<typeof setTimeout> | null = null;
  private waiting: { point: P; turn: number } | null = null;
  private inFlight = false;
  private turn = 0;

  constructor(
    private readonly ask: (point: P) => Promise<A>,
    private readonly answer: (point: P, result: A | Error) => void,
    private readonly restMs = REST_MS,
  ) {}

  /** The pointer is on ``point``: ask for it once it has rested there. */
  move(point: P): void {
    this.cancel();
    const turn = this.turn;
    this.timer = setTimeout(() => {
      this.timer = null;
      this.waiting = { point, turn };
      this.next();
    }, this.restMs);
  }

  /** The pointer left: nothing waits any more, and answers in flight are dropped. */
  cancel(): void {
    this.turn += 1;
    this.waiting = null;
    if (this.timer !== null) clearTimeout(this.timer);
    this.timer = null;
  }

  private next(): void {
    if (this.inFlight || this.waiting === null) return;
    const { point, turn } = this.waiting;
    this.waiting = null;
    this.inFlight = true;
    this.ask(point)
      .catch((error: unknown) => (error instanceof Error ? error : new Error(errorText(error))))
      .then((result) => {
        this.inFlight = false;
        if (turn === this.turn) this.answer(point, result);
        this.next();
      });
  }
}

/** A point's lon/lat as "25.01234° E, 13.5° S" (5 decimals: a few decimetres). */
export const lonLatText = (lon: number, lat: number): string => `${formatLongitude(lon, 5)}, ${formatLatitude(lat, 5)}`;

/** A height, its raster named when ``named``: "height -1502.34 m (nac.tif)", or ``none``
 * without one. */
export function heightText(point: PointHeight, label: string, none: string, named = true): string {
  if (point.height_m === null) return none;
  return `${label} ${point.height_m.toFixed(2)} m${named ? ` (${point.source ?? "?"})` : ""}`;
}

/** One readout element fed by pointer moves: ``show`` writes the text known now, then the
 * text ``describe`` makes of the server's heights for the point. The element's data-state
 * is "pending", "done" or "error"; once done, data-height-m is the first height ("" for
 * none), data-lon and data-lat its ground point as the server answered it. */
export class CursorReadout<P> {
  private readonly requests: RestingRequests<P, PointHeight[]>;
  private known = "";

  constructor(
    private readonly element: HTMLElement,
    ask: (point: P) => Promise<PointHeight[]>,
    private readonly describe: (heights: PointHeight[]) => string,
  ) {
    this.requests = new RestingRequests(ask, (_, result) => this.render(result));
  }

  /** The pointer is on ``point``, of which ``text`` is known at once. */
  show(text: string, point: P): void {
    this.known = text;
    this.element.textContent = text;
    this.element.dataset.state = "pending";
    this.forget();
    this.requests.move(point);
  }

  /** The pointer left the map. */
  clear(): void {
    this.requests.cancel();
    this.element.textContent = "";
    delete this.element.dataset.state;
    this.forget();
  }

  private forget(): void {
    for (const key of ["heightM", "lon", "lat"]) delete this.element.dataset[key];
  }

  private render(result: PointHeight[] | Error): void {
    if (result instanceof Error) {
      this.element.textContent = `${this.known} · no height (${result.message})`;
      this.element.dataset.state = "error";
      return;
    }
    const first = result[0];
    this.element.textContent = [this.known, this.describe(result)].filter(Boolean).join(" · ");
    if (first) {
      this.element.dataset.heightM = first.height_m === null ? "" : String(first.height_m);
      this.element.dataset.lon = String(first.lon);
      this.element.dataset.lat = String(first.lat);
    }
    this.element.dataset.state = "done";
  }
}

/** Feed ``readout`` the lon/lat under the pointer on ``map``: ``toLonLat`` of its map
 * coordinates (metres; a non-finite answer is off the Moon), cleared when it leaves. */
export function trackPointer(map: OlMap, readout: CursorReadout<[number, number]>,
  toLonLat: (x: number, y: number) => [number, number]): void {
  map.on("pointermove", (event) => {
    if (event.dragging) return;
    const [lon, lat] = toLonLat(event.coordinate[0], event.coordinate[1]);
    if (Number.isFinite(lon) && Number.isFinite(lat)) readout.show(`Cursor ${lonLatText(lon, lat)}`, [lon, lat]);
    else readout.clear();
  });
  map.getTargetElement()?.addEventListener("pointerleave", () => readout.clear());
}

/** A readout element over ``map``'s upper right corner (an OpenLayers control), with the
 * id of the map's element and "-readout". */
export function mapReadout(map: OlMap): HTMLElement {
  const element = h("div", { class: "map-readout", id: `${map.getTargetElement()?.id ?? "map"}-readout`, "aria-live": "off" });
  map.addControl(new Control({ element }));
  return element;
}
