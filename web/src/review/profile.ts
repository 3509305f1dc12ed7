// Profiles on the review page: a line drawn on the DEM map (clicks, double-click ends) or
// typed, sampled by the server, charted with its figures, exported as CSV (map metres and
// lon/lat) or PNG, saved with the DEM and listed. The line (map metres of the DEM's CRS)
// shows on every map, with a marker at the sample under the chart's cursor.
import Feature from "ol/Feature";
import type OlMap from "ol/Map";
import LineString from "ol/geom/LineString";
import Point from "ol/geom/Point";
import Draw from "ol/interaction/Draw";
import VectorLayer from "ol/layer/Vector";
import VectorSource from "ol/source/Vector";
import { Circle, Fill, Stroke, Style } from "ol/style";
import { byId, fill, reporting, showAlert } from "../ui/dom";
import { demApi, profileCsv, type MapPoint, type ProfileResult, type SavedProfile } from "./api";
import { chartPng, download, profileChart } from "./chart";
import { formatLine, parseLine } from "./choose";
import { profileFigures, savedList } from "./panels";

const LINE_STYLE = new Style({ stroke: new Stroke({ color: "#ffd400", width: 2.5 }) });
const MARKER_STYLE = new Style({ image: new Circle({ radius: 6, fill: new Fill({ color: "#ffd400" }), stroke: new Stroke({ color: "#04121f", width: 2 }) }) });

export class ProfileTool {
  readonly source = new VectorSource<Feature<LineString | Point>>({ wrapX: false });
  private readonly marker = new Feature<Point>();
  private line: MapPoint[] | null = null;
  private draw: Draw | null = null;
  private readonly drawButton = byId<HTMLButtonElement>("draw-profile");
  private drawMap: OlMap | null = null;

  constructor(private readonly demId: string) {
    this.drawButton.addEventListener("click", () => this.toggleDrawing());
    byId<HTMLFormElement>("line-form").onsubmit = (event) => {
      event.preventDefault();
      void reporting("Profile", () => this.sample(parseLine(byId<HTMLInputElement>("line-text").value)));
    };
    byId("export-csv").onclick = () => void reporting("CSV export", () => this.exportCsv());
    byId("export-png").onclick = () => void reporting("PNG export", () => this.exportPng());
    byId<HTMLFormElement>("save-form").onsubmit = (event) => {
      event.preventDefault();
      void reporting("Save profile", () => this.save());
    };
  }

  /** A vector layer of the line, for one map (every map gets its own on the same source). */
  layer(): VectorLayer<VectorSource<Feature<LineString | Point>>> {
    return new VectorLayer({ source: this.source, style: (feature) => (feature === this.marker ? MARKER_STYLE : LINE_STYLE) });
  }

  /** Draw profiles on ``map``. */
  attach(map: OlMap): void {
    this.drawMap = map;
  }

  private toggleDrawing(): void {
    const map = this.drawMap;
    if (!map) return;
    const on = this.draw === null;
    this.drawButton.setAttribute("aria-pressed", String(on));
    map.getTargetElement()?.classList.toggle("drawing", on);
    if (!on) {
      map.removeInteraction(this.draw!);
      this.draw = null;
      return;
    }
    this.draw = new Draw({ type: "LineString", style: LINE_STYLE });
    this.draw.on("drawend", (event) => {
      const geometry = event.feature.getGeometry() as LineString;
      const line = geometry.getCoordinates().map(([x, y]) => [x, y] as MapPoint);
      // Stop drawing after this event: removed inside it, the Draw would let the finishing
      // double-click through to the map's zoom.
      window.setTimeout(() => this.toggleDrawing(), 0);
      void reporting("Profile", () => this.sample(line));
    });
    map.addInteraction(this.draw);
  }

  /** Sample ``line`` on the server and show its chart and figures. */
  async sample(line: MapPoint[]): Promise<void> {
    this.source.clear();
    this.source.addFeature(new Feature(new LineString(line)));
    byId<HTMLInputElement>("line-text").value = formatLine(line);
    const status = byId("profile-status");
    status.textContent = "Sampling the profile…";
    try {
      const result = await demApi.profile(this.demId, line);
      this.line = line;
      fill(byId("profile-chart"), profileChart(result, (index) => this.moveMarker(result, index)));
      fill(byId("profile-summary"), profileFigures(result.figures));
      const against = result.reference_name ? `compared with ${result.reference_name}` : "no reference to compare with";
      status.textContent = `${result.samples.length} samples every ${result.spacing_m.toFixed(2)} m, ${against}.`;
      for (const id of ["export-csv", "export-png", "save-profile"]) byId<HTMLButtonElement>(id).disabled = false;
      showAlert("");
    } catch (error) {
      status.textContent = "The profile could not be sampled.";
      throw error;
    }
  }

  /** Put the marker on sample ``index`` of the charted profile (none for null). */
  private moveMarker(result: ProfileResult, index: number | null): void {
    const target = this.drawMap?.getTargetElement();
    if (index === null) {
      if (this.source.hasFeature(this.marker)) this.source.removeFeature(this.marker);
      if (target) delete target.dataset.profileCursor;
      return;
    }
    const sample = result.samples[index];
    this.marker.setGeometry(new Point([sample.x, sample.y]));
    if (!this.source.hasFeature(this.marker)) this.source.addFeature(this.marker);
    if (target) target.dataset.profileCursor = `${sample.x.toFixed(2)} ${sample.y.toFixed(2)} ${sample.distance_m.toFixed(2)}`;
  }

  private async exportCsv(): Promise<void> {
    const text = await profileCsv(this.demId, this.line!);
    download(new Blob([text], { type: "text/csv" }), `${this.demId.replace(/[^A-Za-z0-9_.-]+/g, "_")}_profile.csv`);
  }

  private async exportPng(): Promise<void> {
    const svg = document.querySelector<SVGSVGElement>("#profile-chart svg");
    if (!svg) throw new Error("draw a profile first");
    download(await chartPng(svg), "profile.png");
  }

  private async save(): Promise<void> {
    const name = byId<HTMLInputElement>("profile-name");
    await demApi.saveProfile(this.demId, name.value.trim(), this.line!);
    name.value = "";
    await this.loadSaved();
  }

  /** List the DEM's saved profiles. */
  async loadSaved(): Promise<void> {
    const profiles = await demApi.profiles(this.demId);
    const list = byId("saved-profiles");
    fill(list, ...savedList(profiles, {
      show: (profile) => void reporting(`Profile ${profile.name}`, () => this.sample(profile.line as MapPoint[])),
      remove: (profile) => void reporting(`Delete profile ${profile.name}`, () => this.remove(profile)),
    }));
    list.dataset.count = String(profiles.length);
  }

  private async remove(profile: SavedProfile): Promise<void> {
    await demApi.deleteProfile(this.demId, profile.id);
    await this.loadSaved();
  }
}
