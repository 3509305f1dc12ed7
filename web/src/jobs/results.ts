// A finished job's results, shown first on its page: its products (final DEM, ortho image,
// triangulation error map, difference map, report) as named downloads, and its headline
// figures as a table with units. The raw figures of every stage and the list of every file
// stay one click away (folded sections of detail.ts).
import type { Artifact, JobDetail, JobStage } from "../api/types";
import { h } from "../ui/dom";
import { bytes } from "../ui/format";

interface Product {
  label: string;
  what: string;
  artifact: Artifact;
}

/** The final DEM: ``dem.tif`` of the last stage folder that holds one (folders are numbered
 * in pipeline order), as the server names the download ``<pair>_<window>_dem.tif``. */
export function finalDem(artifacts: Artifact[]): Artifact | null {
  const dems = artifacts.filter((a) => /^\d+-[^/]+\/dem\.tif$/.test(a.path)).sort((a, b) => a.path.localeCompare(b.path));
  return dems[dems.length - 1] ?? null;
}

/** The job's products, in the order a user looks for them; missing ones left out. */
export function jobProducts(artifacts: Artifact[]): Product[] {
  const byPath = (pattern: RegExp) => artifacts.find((a) => pattern.test(a.path));
  const dem = finalDem(artifacts);
  const entries: [string, string, Artifact | null | undefined][] = [
    ["Final DEM", `heights in metres above the 1737.4 km sphere (${dem?.path.split("/")[0] ?? ""})`, dem],
    ["Ortho image", "the left image on the DEM grid", byPath(/^60-grid\/ortho\.tif$/)],
    ["Error map", "triangulation error per cell (m)", byPath(/^60-grid\/error\.tif$/)],
    ["Difference map", "DEM minus the reference DTM (m)", byPath(/^95-validate\/[^/]*diff[^/]*\.tif$/)],
    ["Void sources", "where the voids were filled from the reference", byPath(/^80-fill\/source\.tif$/)],
  ];
  return entries.filter((entry): entry is [string, string, Artifact] => Boolean(entry[2]))
    .map(([label, what, artifact]) => ({ label, what, artifact }));
}

interface FigureRow {
  stage: string;
  /** The figure's key in the stage's figures ("group.figure" one level down). */
  key: string;
  name: string;
  value: string;
  unit: string;
}

/** The unit of a figure from its name's suffix (the pipeline's convention: ``_m``,
 * ``_deg``, ``_fraction``, ``_s``, ...); "" for a count or a plain number. */
export function figureUnit(name: string): string {
  const units: [RegExp, string][] = [
    [/_m2$/, "m²"], [/(_m|_metres)$/, "m"], [/_deg$/, "°"], [/_fraction$/, "%"], [/(_s|_seconds)$/, "s"],
    [/_px$/, "px"], [/_per_second$/, "per s"], [/^(rmse|nmad|bias|le90|std|mean|median|std_after_bias_removal)$/, "m"],
  ];
  return units.find(([pattern]) => pattern.test(name))?.[1] ?? "";
}

/** A figure's name in words, its unit suffix dropped (the table's unit column has it):
 * "posting_m" -> "posting". */
export function figureName(name: string): string {
  return name.replace(/_(m2|m|metres|deg|s|seconds|px)$/, "").replace(/_/g, " ");
}

/** A figure's value in its unit: fractions as percentages, others to 4 significant digits;
 * a pair of numbers as "a, b". */
export function figureValue(name: string, value: unknown): string | null {
  const number = (v: number) => (figureUnit(name) === "%" ? (100 * v).toPrecision(3) : Number.isInteger(v) ? String(v) : v.toPrecision(4));
  if (typeof value === "number" && Number.isFinite(value)) return number(value);
  if (typeof value === "boolean") return value ? "yes" : "no";
  if (Array.isArray(value) && value.length <= 3 && value.every((v) => typeof v === "number")) return value.map(number).join(", ");
  return null;
}

/** The headline figures: every number (and short list of numbers) a stage reports at its
 * top level or one level down, named "group figure"; text, paths and long lists left to the
 * raw figures. */
export function headlineFigures(stages: JobStage[]): FigureRow[] {
  const rows: FigureRow[] = [];
  for (const stage of stages) {
    for (const [name, value] of Object.entries(stage.figures ?? {})) {
      const text = figureValue(name, value);
      if (text !== null) rows.push({ stage: stage.name, key: name, name: figureName(name), value: text, unit: figureUnit(name) });
      else if (value && typeof value === "object" && !Array.isArray(value) && name !== "steps") {
        for (const [inner, innerValue] of Object.entries(value as Record<string, unknown>)) {
          const innerText = figureValue(inner, innerValue);
          if (innerText !== null) rows.push({ stage: stage.name, key: `${name}.${inner}`, name: `${figureName(name)} ${figureName(inner)}`, value: innerText, unit: figureUnit(inner) });
        }
      }
    }
  }
  return rows;
}

/** The results section of a job (its products and headline figures). */
export function results(job: JobDetail, artifacts: Artifact[]): HTMLElement {
  const products = jobProducts(artifacts);
  const validated = artifacts.some((a) => a.path === "95-validate/figures.json");
  const rows = products.map((p) => h("tr", { "data-product": p.label },
    h("th", { scope: "row" }, p.label),
    h("td", {}, p.what),
    h("td", {}, bytes(p.artifact.size)),
    h("td", {}, h("a", { href: p.artifact.url, download: "", "data-path": p.artifact.path, class: "button" }, "Download"))));
  if (validated) {
    rows.push(h("tr", { "data-product": "Report" }, h("th", { scope: "row" }, "Report"),
      h("td", {}, "geometry, accuracy against the reference, voids, plots (HTML)"), h("td", {}, "–"),
      h("td", {}, h("a", { href: `/api/jobs/${encodeURIComponent(job.id)}/report`, target: "_blank", rel: "noopener", class: "button" }, "Open"))));
  }
  const figures = headlineFigures(job.stages.filter((s) => ["grid", "align", "offset", "fill", "validate", "mosaic"].includes(s.name)));
  return h("section", { "aria-label": "Results", id: "results" }, h("h3", {}, "Results"),
    products.length
      ? h("table", { class: "data results" }, h("caption", {}, "Products (GeoTIFF, local stereographic map on the 1737.4 km sphere)"),
        h("thead", {}, h("tr", {}, ...["Product", "What", "Size", ""].map((t) => h("th", { scope: "col" }, t)))),
        h("tbody", {}, ...rows))
      : h("p", { class: "note" }, "No product yet: the job has not written a DEM."),
    figures.length
      ? h("table", { class: "data key-figures" }, h("caption", {}, "Figures"),
        h("thead", {}, h("tr", {}, ...["Stage", "Figure", "Value", "Unit"].map((t) => h("th", { scope: "col" }, t)))),
        h("tbody", {}, ...figures.map((row) => h("tr", { "data-figure": row.key, "data-stage": row.stage }, h("td", {}, row.stage), h("th", { scope: "row" }, row.name),
          h("td", { class: "number" }, row.value), h("td", {}, row.unit)))))
      : null);
}
