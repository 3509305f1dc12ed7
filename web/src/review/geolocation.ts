// The review's lead panel: what the align stage moved the DEM by (the supplied cameras'
// geolocation error, in map metres east, north, up, and degrees) and its confidence, set
// beside the residual offset the validation measured after that move; and the downloads
// of the DEM, its ortho image and its difference map with a one-line GDAL recipe to open
// the DEM straight from the server; and, for a job DEM, a validation job against any
// catalogued DTM.
import { send } from "../api/client";
import { api } from "../api/endpoints";
import type { Schemas } from "../api/types";
import { fill, h, reporting } from "../ui/dom";
import { num } from "../ui/format";
import type { DemDetail } from "./api";

type ValidationOut = Schemas["ValidationOut"];

type Geolocation = NonNullable<DemDetail["geolocation"]>;

const CLEAR_CONFIDENCE = 1.5;

/** The residual horizontal offset (m) of the validation figures, or null. */
function residualOffset(validation: Record<string, unknown> | null): number | null {
  const offset = (validation?.horizontal_offset ?? {}) as Record<string, unknown>;
  return typeof offset.magnitude_m === "number" ? offset.magnitude_m : null;
}

function shiftFacts(shift: Geolocation, residual: number | null): HTMLElement {
  const confidence = shift.confidence;
  const items: [string, string, string][] = [
    ["horizontal", "Applied horizontal shift", `${num(shift.horizontal_m, 1)} m`],
    ["east", "east", `${num(shift.east_m, 1)} m`],
    ["north", "north", `${num(shift.north_m, 1)} m`],
    ["vertical", "Applied vertical shift", `${num(shift.vertical_m, 1)} m`],
    ["rotation", "Rotation", `${num(shift.rotation_deg, 4)}°`],
    ["confidence", "Confidence", confidence === null ? "–"
      : `${num(confidence, 2)} (${confidence >= CLEAR_CONFIDENCE ? "clear" : "ambiguous"})`],
    ["residual", "Residual horizontal offset", `${num(residual, 3)} m`],
    ["rmse_before", "RMSE before", `${num(shift.residual_before?.rmse, 2)} m`],
    ["rmse_after", "RMSE after", `${num(shift.residual_after?.rmse, 2)} m`],
  ];
  return h("dl", { class: "facts", id: "geolocation-figures" },
    ...items.flatMap(([key, term, value]) => [h("dt", {}, term), h("dd", { "data-figure": key }, value)]));
}

/** The geolocation panel's content for ``dem``. */
export function geolocationPanel(dem: DemDetail): HTMLElement[] {
  const shift = dem.geolocation;
  const residual = residualOffset(dem.validation);
  if (!shift) {
    const why = dem.kind === "job" ? "this job ran no align stage" : `a ${dem.kind} DEM has no alignment record`;
    return [h("p", { class: "shift", id: "geolocation-lead" }, `No geolocation correction on record: ${why}. `,
      "Positions and heights are the supplied cameras' own.")];
  }
  if (!shift.aligned) {
    return [h("p", { class: "shift", id: "geolocation-lead" },
      h("strong", {}, "Not aligned: "), `${shift.reason ?? "the align stage kept the DEM in place"}. `,
      "Positions and heights are the supplied cameras' own; their error is unknown without a reference.")];
  }
  return [
    h("p", { class: "shift", id: "geolocation-lead" },
      "The supplied cameras placed this DEM ", h("strong", {}, `${num(shift.horizontal_m, 1)} m`),
      " off horizontally and ", h("strong", {}, `${num(shift.vertical_m, 1)} m`),
      " vertically: the align stage moved it onto the reference. ",
      `What remains after that move is ${num(residual, 3)} m (the validation's horizontal offset).`),
    shiftFacts(shift, residual),
  ];
}

/** Download links (named files) and the GDAL/QGIS recipe for the DEM. */
export function downloadsPanel(dem: DemDetail): HTMLElement[] {
  if (!dem.downloads.length) return [h("p", { class: "note" }, "Nothing to download.")];
  const links = h("ul", { class: "downloads", id: "download-list" },
    ...dem.downloads.map((item) => h("li", {},
      h("a", { href: item.url, download: item.name, "data-layer": item.layer }, item.name))));
  const demFile = dem.downloads.find((item) => item.layer === "dem");
  if (!demFile) return [links];
  const url = new URL(demFile.url, window.location.origin).toString();
  const command = `GDAL_HTTP_HEADERS="Authorization: Bearer $OHRC_TOKEN" gdalinfo /vsicurl/${url}`;
  return [links, h("div", { class: "recipe" },
    h("p", { class: "note" }, "Open the DEM in place (GDAL, or QGIS: Layer › Add Raster Layer › Protocol HTTP(S) with this URL and the header):"),
    h("code", { id: "gdal-recipe" }, command))];
}

/** For a job DEM: a chooser of the catalogued DTMs and a button that queues a validation
 * job (align..validate on the job's own stages, against the chosen DTM), then links it. */
export async function validateLaterPanel(dem: DemDetail): Promise<HTMLElement[]> {
  if (dem.kind !== "job") return [];
  const dtms = await api.referenceDtms();
  if (!dtms.length) return [h("p", { class: "note" }, "No reference DTM is catalogued: ingest one to validate this DEM against it.")];
  const chooser = h("select", { id: "validate-dtm" },
    ...dtms.map((dtm) => h("option", { value: String(dtm.id), selected: `dtm:${dtm.id}` === dem.reference }, dtm.path.split("/").pop() ?? dtm.path)));
  const button = h("button", { type: "button", id: "validate-run" }, "Validate against this DTM");
  const result = h("p", { class: "note", id: "validate-result", "aria-live": "polite" });
  button.addEventListener("click", () => void reporting("Validation job", async () => {
    button.disabled = true;
    try {
      const queued = await send<ValidationOut>(`/api/dems/${encodeURIComponent(dem.id)}/validate`, { reference_dtm: Number(chooser.value) });
      fill(result, `Validation job queued (${queued.stages}): `, h("a", { href: `jobs.html?id=${queued.job_id}`, id: "validate-job" }, `job ${queued.job_id.slice(0, 8)}`),
        "; review its DEM when it has finished.");
    } finally {
      button.disabled = false;
    }
  }));
  const why = dem.reference ? "Validate again against another catalogued DTM" : "This DEM has no reference: validate it against a catalogued DTM";
  return [h("div", { class: "toolbar" }, h("label", { for: "validate-dtm" }, `${why} (a job running align..validate on this job's stages)`), chooser, button), result];
}
