// The DEM review page: pick a DEM (?dem=<id>, or ?job=<id> for a job's most finished DEM),
// see it beside its reference in the DEM's own map CRS (one shared view), compare them by
// swipe or blend, shade them (style, sun azimuth and elevation), read the difference map
// with its legend and the job's validation figures, draw and save profiles, open the 3D view.
// The page leads with the DEM's geolocation (the align stage's shift beside the residual
// offset); downloads, and the landing-site hazard map, follow the comparison. Every map
// reads out the lon/lat under the pointer with the DEM's and the reference's heights.
import "ol/ol.css";
import "../styles.css";
import "./review.css";
import "../ui/header";
import type OlMap from "ol/Map";
import type { PointHeight } from "../api/types";
import { lunarLonLat } from "../geo/projections";
import { CursorReadout, heightText, mapReadout, trackPointer } from "../geo/readout";
import { updateUrl, urlParams } from "../state/url";
import { byId, fill, h, reporting, showAlert } from "../ui/dom";
import { num } from "../ui/format";
import { demApi, type DemDetail, type DemTiles } from "./api";
import { chooseDem } from "./choose";
import { Comparison, type CompareMode } from "./compare";
import { DemLayer, demProjection, reviewMap, sharedView, type Shading } from "./maps";
import { downloadsPanel, geolocationPanel, validateLaterPanel } from "./geolocation";
import { HazardTool } from "./hazards";
import { legendBar, validationTable } from "./panels";
import { ProfileTool } from "./profile";
import { divideX } from "./swipe";

const SHADED_STYLES = ["hillshade", "multidirectional", "color-relief", "slope"];

function shading(): Shading {
  const value = (id: string, fallback: number) => {
    const input = byId<HTMLInputElement>(id);
    const number = input.valueAsNumber;
    const valid = Number.isFinite(number) && number >= Number(input.min) && number <= Number(input.max);
    input.setAttribute("aria-invalid", String(!valid));
    return valid ? number : fallback;
  };
  return { style: byId<HTMLSelectElement>("style").value, azimuth: value("azimuth", 315), elevation: value("elevation", 45) };
}

class ReviewPage {
  private maps: OlMap[] = [];
  private layers: DemLayer[] = [];
  private comparison: Comparison | null = null;

  constructor(private readonly dem: DemDetail, private readonly tiles: DemTiles) {}

  async show(): Promise<void> {
    const dem = this.dem;
    const hasReference = dem.reference !== null;
    const select = byId<HTMLSelectElement>("style");
    const styles = this.tiles.styles.filter((style) => SHADED_STYLES.includes(style));
    fill(select, ...styles.map((style) => h("option", { value: style, selected: style === (urlParams().get("style") ?? "hillshade") }, style)));
    fill(byId("dem-summary"), `${dem.label}: ${dem.width} × ${dem.height} cells at ${num(dem.posting_m, 3)} m, heights ${num(dem.height_min_m)} to ${num(dem.height_max_m)} m, reference ${dem.reference_label ?? "none"}.`);
    const projection = demProjection(this.tiles);
    const view = sharedView(this.tiles, projection);
    const shade = shading();
    const demLayer = new DemLayer(this.tiles, projection, "dem", shade);
    const profile = new ProfileTool(dem.id);
    this.layers = [demLayer];
    const leftLayers = [demLayer.layer];
    if (hasReference) {
      const overlay = new DemLayer(this.tiles, projection, "reference", shade);
      const right = new DemLayer(this.tiles, projection, "reference", shade);
      this.layers.push(overlay, right);
      leftLayers.push(overlay.layer);
      const left = reviewMap(byId("dem-map"), view, [...leftLayers, profile.layer()]);
      this.comparison = new Comparison(left, overlay.layer);
      this.maps.push(left, reviewMap(byId("reference-map"), view, [right.layer, profile.layer()]));
      const difference = new DemLayer(this.tiles, projection, "dem", { ...shade, style: "difference" });
      this.maps.push(reviewMap(byId("difference-map"), view, [difference.layer, profile.layer()]));
    } else {
      this.maps.push(reviewMap(byId("dem-map"), view, [demLayer.layer, profile.layer()]));
      fill(byId("reference-map"), h("p", { class: "note" }, "This DEM has no reference DTM."));
      fill(byId("difference-map"), h("p", { class: "note" }, "No difference without a reference DTM."));
      byId<HTMLSelectElement>("compare-mode").disabled = true;
    }
    const hazardBase = new DemLayer(this.tiles, projection, "dem", { ...shade, style: "hillshade" });
    const hazardMap = reviewMap(byId("hazard-map"), view, [hazardBase.layer]);
    this.maps.push(hazardMap);
    new HazardTool(dem.id, hazardMap, projection);
    fill(byId("geolocation-body"), ...geolocationPanel(dem));
    fill(byId("downloads"), ...downloadsPanel(dem));
    for (const map of this.maps) {
      const readout = new CursorReadout<[number, number]>(mapReadout(map), ([lon, lat]) => this.heightsAt(lon, lat), describeHeights);
      trackPointer(map, readout, (x, y) => lunarLonLat(projection.getCode(), x, y));
    }
    view.fit(this.tiles.extent, { size: this.maps[0].getSize() });
    profile.attach(this.maps[0]);
    this.wireControls();
    fill(byId("validation"), validationTable(dem.validation));
    await Promise.all([
      this.showLegends(),
      hasReference ? this.differenceLegend() : Promise.resolve(),
      profile.loadSaved(),
      validateLaterPanel(dem).then((panel) => fill(byId("validate-later"), ...panel)),
    ]);
  }

  /** The DEM's height at a point and, when it has one, its reference's. */
  private heightsAt(lon: number, lat: number): Promise<PointHeight[]> {
    const ids = [this.dem.id, this.dem.reference].filter((id): id is string => Boolean(id));
    return Promise.all(ids.map((id) => demApi.height(id, lon, lat)));
  }

  private wireControls(): void {
    const restyle = () => {
      const shade = shading();
      updateUrl({ style: shade.style === "hillshade" ? null : shade.style });
      for (const layer of this.layers) layer.setShading(shade);
      void reporting("Legend", () => this.showLegends());
    };
    for (const id of ["style", "azimuth", "elevation"]) byId(id).addEventListener("change", restyle);
    const compare = () => {
      const mode = byId<HTMLSelectElement>("compare-mode").value as CompareMode;
      const fraction = byId<HTMLInputElement>("swipe").valueAsNumber / 100;
      this.comparison?.set(mode, fraction, byId<HTMLInputElement>("opacity").valueAsNumber / 100);
      byId<HTMLInputElement>("swipe").disabled = mode !== "swipe"; // each slider acts in its mode only
      byId<HTMLInputElement>("opacity").disabled = mode !== "blend";
      const divide = byId("swipe-divide");
      divide.hidden = mode !== "swipe";
      divide.style.left = `${divideX(fraction, byId("dem-map").clientWidth)}px`;
      document.body.dataset.compare = mode;
    };
    for (const id of ["compare-mode", "swipe", "opacity"]) byId(id).addEventListener("input", compare);
    byId("view3d").onclick = () => void this.open3d();
  }

  private async showLegends(): Promise<void> {
    const style = shading().style;
    const legend = await demApi.legend(this.dem.id, style);
    fill(byId("style-legend"), legendBar(legend, `${style} (both maps)`));
  }

  private async differenceLegend(): Promise<void> {
    const legend = await demApi.legend(this.dem.id, "difference");
    fill(byId("difference-legend"), legendBar(legend, "DEM − reference"));
  }

  /** Load the DEM in the 3D view and open it in a new tab (opened first, so that the
   * browser does not take it for a pop-up, and closed again if the server refuses). */
  private async open3d(): Promise<void> {
    const button = byId<HTMLButtonElement>("view3d");
    const tab = window.open("", "_blank");
    button.disabled = true;
    try {
      const scene = await demApi.view3d(this.dem.id);
      const port = new URL(scene.url).port;
      fill(byId("view3d-note"), "3D view of this instance on port ", h("a", { href: scene.url, target: "_blank", rel: "noopener", id: "view3d-link" }, port),
        " (OHRC_VISER_PORT sets it)");
      if (tab) {
        tab.opener = null;
        tab.location.href = scene.url;
      } else {
        window.open(scene.url, "_blank", "noopener");
      }
      showAlert("");
    } catch (error) {
      tab?.close();
      throw error;
    } finally {
      button.disabled = false;
    }
  }
}

/** The readout of the DEM's height and its reference's (named by its file). */
function describeHeights([dem, reference]: PointHeight[]): string {
  const parts = [heightText(dem, "DEM", "no DEM height here", false)];
  if (reference) parts.push(heightText(reference, "reference", "no reference height here"));
  return parts.join(" · ");
}

async function start(): Promise<void> {
  const params = urlParams();
  const dems = await demApi.dems();
  const picker = byId<HTMLSelectElement>("dem-select");
  const chosen = chooseDem(dems, params.get("dem"), params.get("job"));
  fill(picker, ...dems.map((dem) => h("option", { value: dem.id, selected: dem.id === chosen?.id }, dem.label)));
  picker.addEventListener("change", () => {
    const url = new URL(window.location.href);
    url.search = `?dem=${encodeURIComponent(picker.value)}`;
    window.location.assign(url.toString());
  });
  if (!chosen) {
    fill(byId("dem-summary"), "No DEM yet: run a job from a pair page, then review its DEM here.");
    return;
  }
  updateUrl({ dem: chosen.id, job: null });
  const [dem, tiles] = await Promise.all([demApi.dem(chosen.id), demApi.tiles(chosen.id)]);
  document.title = `Review ${dem.label} · OHRC DEM Studio`;
  await new ReviewPage(dem, tiles).show();
}

void reporting("Review", start).then(() => {
  document.body.dataset.ready = "true";
});
