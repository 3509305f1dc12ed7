// The landing-site hazard panel: lander baselines and thresholds sent to the server, the
// hazard map drawn over the DEM's hillshade on its own map (sharing the review's view), a
// landing ellipse placed by a click (its axes and azimuth typed), the figures (slope and
// roughness per baseline, class shares, the ellipse's safe share) and GeoTIFF exports.
import Feature from "ol/Feature";
import type OlMap from "ol/Map";
import type MapBrowserEvent from "ol/MapBrowserEvent";
import Polygon from "ol/geom/Polygon";
import ImageLayer from "ol/layer/Image";
import VectorLayer from "ol/layer/Vector";
import type { Projection } from "ol/proj";
import ImageStatic from "ol/source/ImageStatic";
import VectorSource from "ol/source/Vector";
import { Fill, Stroke, Style } from "ol/style";
import { request } from "../api/client";
import type { Schemas } from "../api/types";
import { byId, fill, h, reporting } from "../ui/dom";
import { num } from "../ui/format";

export type HazardResult = Schemas["HazardsOut"];
type Ellipse = [number, number, number, number, number];

const ELLIPSE_STYLE = new Style({ stroke: new Stroke({ color: "#4fb3ff", width: 2.5, lineDash: [8, 5] }), fill: new Fill({ color: "#4fb3ff18" }) });

/** Numbers typed as "a, b" (comma or space separated); an Error naming the field otherwise. */
export function parseNumbers(text: string, field: string, count?: number): number[] {
  const values = text.split(/[\s,;]+/).filter(Boolean).map(Number);
  if (!values.length || !values.every((v) => Number.isFinite(v) && v > 0) || (count !== undefined && values.length !== count)) {
    throw new Error(`${field}: type ${count ?? "one or more"} positive numbers separated by commas`);
  }
  return values;
}

/** The ellipse's outline (map m): ``steps`` points, the major axis at ``azimuth`` (deg
 * clockwise from north). */
export function ellipseRing([x, y, major, minor, azimuth]: Ellipse, steps = 96): [number, number][] {
  const turn = (azimuth * Math.PI) / 180;
  return Array.from({ length: steps + 1 }, (_, i) => {
    const t = (2 * Math.PI * i) / steps;
    const along = major * Math.cos(t);
    const across = minor * Math.sin(t);
    return [x + along * Math.sin(turn) + across * Math.cos(turn), y + along * Math.cos(turn) - across * Math.sin(turn)];
  });
}

export class HazardTool {
  private readonly overlay = new ImageLayer<ImageStatic>({ opacity: 0.85 });
  private readonly ellipseSource = new VectorSource<Feature<Polygon>>({ wrapX: false });
  private ellipse: Ellipse | null = null;
  private placing = false;

  constructor(private readonly demId: string, private readonly map: OlMap, private readonly projection: Projection) {
    map.addLayer(this.overlay);
    map.addLayer(new VectorLayer({ source: this.ellipseSource, style: ELLIPSE_STYLE }));
    byId<HTMLFormElement>("hazard-form").onsubmit = (event) => {
      event.preventDefault();
      void reporting("Hazards", () => this.run());
    };
    byId("draw-ellipse").onclick = () => this.togglePlacing();
    map.on("click", (event) => this.place(event));
  }

  private togglePlacing(): void {
    this.placing = !this.placing;
    byId("draw-ellipse").setAttribute("aria-pressed", String(this.placing));
    this.map.getTargetElement()?.classList.toggle("drawing", this.placing);
  }

  private place(event: MapBrowserEvent): void {
    if (!this.placing) return;
    this.togglePlacing();
    void reporting("Landing ellipse", async () => {
      const [major, minor] = parseNumbers(byId<HTMLInputElement>("ellipse-axes").value, "ellipse semi-axes", 2);
      const azimuth = byId<HTMLInputElement>("ellipse-azimuth").valueAsNumber || 0;
      const [x, y] = event.coordinate;
      this.ellipse = [x, y, Math.max(major, minor), Math.min(major, minor), azimuth];
      this.ellipseSource.clear();
      this.ellipseSource.addFeature(new Feature(new Polygon([ellipseRing(this.ellipse)])));
      await this.run();
    });
  }

  /** Ask the server for the hazards under the form's parameters and show them. */
  async run(): Promise<void> {
    const params = new URLSearchParams();
    for (const baseline of parseNumbers(byId<HTMLInputElement>("hazard-baselines").value, "lander baselines")) {
      params.append("baseline_m", String(baseline));
    }
    params.set("max_slope_deg", byId<HTMLInputElement>("hazard-slope").value);
    params.set("max_roughness_m", byId<HTMLInputElement>("hazard-roughness").value);
    for (const value of this.ellipse ?? []) params.append("ellipse", value.toFixed(3));
    const status = byId("hazard-figures");
    status.dataset.state = "running";
    const result = await request<HazardResult>(`/api/dems/${encodeURIComponent(this.demId)}/hazards?${params}`);
    this.overlay.setSource(new ImageStatic({ url: result.overlay_url, imageExtent: result.extent, projection: this.projection, interpolate: false }));
    fill(byId("hazard-legend"), h("span", { class: "legend-title" }, "Hazard map:"),
      ...result.classes.map((item) => h("span", { class: "legend-entry", "data-code": item.code },
        h("span", { class: "swatch", style: `background: rgba(${item.rgba.slice(0, 3).join(",")}, ${item.rgba[3] / 255})` }), item.name)));
    fill(status, hazardFigures(result));
    fill(byId("hazard-exports"), h("p", { class: "note" }, "GeoTIFF exports on the DEM's grid:"),
      h("ul", { class: "downloads" }, ...Object.entries(result.export_urls).map(([name, url]) =>
        h("li", {}, h("a", { href: url, "data-export": name }, `${name.replace("_", " ")}.tif`)))));
    status.dataset.state = "done";
  }
}

/** The hazard figures as tables: per baseline, and the class and ellipse shares. */
export function hazardFigures(result: HazardResult): HTMLElement {
  const pct = (value: number | null | undefined) => (value === null || value === undefined ? "–" : `${num(value * 100, 1)} %`);
  const rows = result.baselines.map((b) => h("tr", { "data-baseline": b.baseline_m },
    h("th", { scope: "row" }, `${num(b.baseline_m, 1)} m (window ${num(b.window_m, 2)} m, ${b.window_cells} cells)`),
    h("td", { "data-figure": "slope_median" }, `${num(b.slope_deg.median, 1)}°`),
    h("td", { "data-figure": "slope_p95" }, `${num(b.slope_deg.p95, 1)}°`),
    h("td", {}, `${num(b.roughness_m.median, 3)} m`),
    h("td", {}, `${num(b.roughness_m.p95, 3)} m`)));
  const ellipse = result.ellipse;
  return h("div", {},
    h("table", { class: "figures", id: "hazard-table" },
      h("caption", {}, `Planes over the lander baseline; hazard above ${num(result.max_slope_deg, 1)}° or ${num(result.max_roughness_m, 2)} m RMS`),
      h("thead", {}, h("tr", {}, h("th", {}, "baseline"), h("th", {}, "slope median"), h("th", {}, "slope p95"),
        h("th", {}, "roughness median"), h("th", {}, "roughness p95"))),
      h("tbody", {}, ...rows)),
    h("dl", { class: "facts", id: "hazard-shares" },
      h("dt", {}, "Safe (of the DEM's cells)"), h("dd", { "data-figure": "safe" }, pct(result.fractions.safe)),
      h("dt", {}, "Too steep"), h("dd", {}, pct(result.fractions.steep)),
      h("dt", {}, "Too rough"), h("dd", {}, pct(result.fractions.rough)),
      h("dt", {}, "Landing ellipse"), h("dd", { "data-figure": "ellipse_safe" }, ellipse
        ? `${pct(ellipse.safe_fraction)} safe of ${num(ellipse.area_m2, 0)} m² (${pct(ellipse.no_data_fraction)} without heights)`
        : "none: press Draw landing ellipse, then click its centre on the hazard map")));
}
