// The job form of the pair page: the reference DTM, the stages to run and every pipeline
// parameter, each field generated from the parameter's declaration (GET /api/stages gives
// each stage's parameters as JSON Schema; see parameterFields.ts). The main parameters are
// shown, the advanced ones folded away by stage. Values live in the URL (dtm, first, last,
// and each parameter under its own name) and become the body of POST /api/jobs.
import { pipelineStages, type PipelineStage } from "../api/endpoints";
import type { EstimateRequest, ReferenceDtm } from "../api/types";
import { coveredFraction, type LonLatBox } from "../geo/region";
import { updateUrl, urlParams } from "../state/url";
import { h, reporting } from "../ui/dom";
import { defaultText, labelText, parameterValue, type ParameterSchema } from "./parameterFields";

/** The URL value of the reference DTM field when the user chose none. */
const NO_DTM = "none";

export interface JobChoices {
  parameters: Record<string, unknown>;
  reference_dtm?: number;
  stages?: string;
  posting_m?: number;
  /** The tile side (px) the estimate needs: the field's value, else its default. */
  tile_px: number;
  matcher: NonNullable<EstimateRequest["matcher"]>;
  alignment: NonNullable<EstimateRequest["alignment"]>;
  subpixel: NonNullable<EstimateRequest["subpixel"]>;
}

/** "FIRST..LAST" for a range of ``stages`` (the pipeline's names, in order; undefined for
 * all of them); an error for an unknown stage or a reversed range. */
export function stageRange(stages: readonly string[], first: string, last: string): string | undefined {
  const i = stages.indexOf(first);
  const j = stages.indexOf(last);
  if (i < 0 || j < 0) throw new Error(`unknown stage ${i < 0 ? first : last}: choose one of ${stages.join(", ")}`);
  if (i > j) throw new Error(`the first stage (${first}) comes after the last one (${last})`);
  if (i === 0 && j === stages.length - 1) return undefined;
  return i === j ? first : `${first}..${last}`;
}

type Control = HTMLInputElement | HTMLSelectElement | HTMLTextAreaElement;

/** The control of one parameter: a choice list for enumerations and booleans (the first
 * option, empty, keeps the default), a number field, a text field, or a JSON text area. */
export function parameterControl(name: string, schema: ParameterSchema, value: string): Control {
  const id = `param-${name}`;
  const choices = schema.enum ?? (schema.type === "boolean" ? ["true", "false"] : null);
  const common = { id, name, title: schema.description, "data-parameter": name };
  if (choices) {
    return h("select", common, h("option", { value: "" }, `default (${defaultText(schema)})`),
      ...choices.map((choice) => h("option", { value: choice, selected: value === choice }, choice)));
  }
  if (Array.isArray(schema.type)) {
    return h("textarea", { ...common, spellcheck: "false", placeholder: "GeoJSON" }, value);
  }
  const numeric = schema.type === "number" || schema.type === "integer";
  return h("input", {
    ...common, type: numeric ? "number" : "text", value, placeholder: defaultText(schema),
    min: schema.minimum ?? schema.exclusiveMinimum, max: schema.maximum,
    step: schema.type === "integer" ? "1" : numeric ? "any" : undefined,
  });
}

export class JobForm {
  private readonly dtm: HTMLSelectElement;
  private readonly first: HTMLSelectElement;
  private readonly last: HTMLSelectElement;
  private readonly main: HTMLElement;
  private readonly advanced: HTMLElement;
  private readonly fields = new Map<string, { control: Control; schema: ParameterSchema }>();
  private stages: string[] = [];

  /** Settles once the stages and their parameters have been shown (or the error reported). */
  readonly loaded: Promise<unknown>;

  private readonly dtmNote: HTMLElement;

  constructor(container: HTMLElement, dtms: ReferenceDtm[], footprint: LonLatBox | null,
    private readonly defaultPosting: number, private readonly changed: () => void) {
    const params = urlParams();
    const covering = footprint ? coveringDtm(dtms, footprint) : null;
    // "none" in the URL is the user's choice of no DTM; no dtm at all, the default.
    const asked = params.get("dtm");
    const chosen = asked === NO_DTM ? "" : asked ?? (covering ? String(covering.dtm.id) : "");
    const coverage = (d: ReferenceDtm) => {
      if (!footprint) return "";
      const box = dtmBox(d);
      const fraction = box ? coveredFraction(footprint, box) : 0;
      return fraction > 0 ? `, covers ${(fraction * 100).toFixed(0)} % of the pair` : ", outside the pair";
    };
    this.dtm = h("select", { id: "reference-dtm" }, h("option", { value: "", selected: chosen === "" }, "none"),
      ...dtms.map((d) => h("option", { value: d.id, selected: chosen === String(d.id), title: d.path },
        `${d.path.split("/").pop()} (${d.resolution_x.toFixed(1)} m, ${(d.nodata_fraction * 100).toFixed(0)} % void${coverage(d)})`)));
    this.dtmNote = h("p", { class: "note", id: "dtm-note", "aria-live": "polite" });
    this.first = h("select", { id: "first-stage" });
    this.last = h("select", { id: "last-stage" });
    this.main = h("div", { class: "form-grid", id: "main-parameters" },
      field("Reference DTM", this.dtm), field("First stage", this.first), field("Last stage", this.last));
    this.advanced = h("details", { id: "advanced-parameters" }, h("summary", {}, "Advanced parameters"));
    container.append(this.main, this.dtmNote,
      h("p", { class: "note", id: "posting-hint" }, `Empty fields keep their defaults; an empty posting is the pair's expected posting, ${defaultPosting.toFixed(2)} m.`),
      this.advanced);
    for (const control of [this.dtm, this.first, this.last]) control.addEventListener("change", () => this.save());
    this.dtm.addEventListener("change", () => this.explainDtm(dtms.length > 0));
    this.explainDtm(dtms.length > 0);
    this.loaded = reporting("Pipeline stages", async () => this.showStages(await pipelineStages()));
  }

  /** Fill the stage choices (the URL's, else the whole pipeline) and one field per parameter. */
  private showStages(stages: PipelineStage[]): void {
    const params = urlParams();
    this.stages = stages.map((stage) => stage.name);
    const options = (chosen: string | undefined) => stages.map((stage) =>
      h("option", { value: stage.name, selected: chosen === stage.name, title: stage.description }, stage.name));
    this.first.replaceChildren(...options(params.get("first") ?? this.stages[0]));
    this.last.replaceChildren(...options(params.get("last") ?? this.stages[this.stages.length - 1]));
    for (const stage of stages) {
      const advanced: HTMLElement[] = [];
      for (const [name, schema] of Object.entries(stage.parameters.properties)) {
        if (this.fields.has(name)) continue;  // one field per parameter, at its first stage
        const control = parameterControl(name, schema, params.get(name) ?? "");
        if (name === "posting_m") control.setAttribute("placeholder", this.defaultPosting.toFixed(2));
        control.addEventListener("change", () => this.save());
        this.fields.set(name, { control, schema });
        const row = field(labelText(name, schema), control, schema.description);
        if (schema["x-advanced"]) advanced.push(row);
        else this.main.append(row);
      }
      if (advanced.length) {
        this.advanced.append(h("fieldset", { "data-stage": stage.name }, h("legend", {}, stage.name), ...advanced));
      }
    }
    this.changed();  // the estimate needs the declared defaults (tile_px)
  }

  /** Say what the reference DTM choice does; with none, what is lost. */
  private explainDtm(catalogued: boolean): void {
    const none = this.dtm.value === "";
    this.dtmNote.classList.toggle("warning", none);
    this.dtmNote.textContent = none
      ? `No reference DTM${catalogued ? "" : " (none is catalogued: ingest a NAC DTM to add one)"}: the align, offset, fill and validate stages are skipped, ` +
        "so the DEM keeps the supplied cameras' geolocation (it can be hundreds of metres off, horizontally and in height) " +
        "and gets no accuracy figures; it can be validated later from the review page."
      : "The DEM will be aligned to this DTM (horizontal and vertical shift), its voids filled from it, and validated against it.";
  }

  private save(): void {
    const parameters = Object.fromEntries([...this.fields].map(([name, { control }]) => [name, control.value.trim()]));
    updateUrl({ ...parameters, dtm: this.dtm.value || NO_DTM,
      first: this.first.value === this.stages[0] ? null : this.first.value,
      last: this.last.value === this.stages[this.stages.length - 1] ? null : this.last.value });
    this.changed();
  }

  /** The chosen stage range: undefined for the whole pipeline, also before the list has come
   * when the URL names no stage; an Error while a named range cannot be checked yet. */
  private stageChoice(): string | undefined {
    if (this.stages.length > 0) return stageRange(this.stages, this.first.value, this.last.value);
    const params = urlParams();
    if (!params.get("first") && !params.get("last")) return undefined;
    throw new Error("the pipeline's stages have not arrived yet (GET /api/stages): wait a moment, or reload the page");
  }

  /** The tile side: the value given, else the declared default; an Error before the
   * pipeline's declarations have come. */
  private tilePx(given: unknown): number {
    const value = given ?? this.fields.get("tile_px")?.schema.default;
    if (typeof value !== "number") throw new Error("the pipeline's parameters have not arrived yet (GET /api/stages): wait a moment");
    return value;
  }

  /** The form's choices: every parameter given a value; throws an Error naming the field. */
  choices(): JobChoices {
    const parameters: Record<string, unknown> = {};
    for (const [name, { control, schema }] of this.fields) {
      const value = parameterValue(name, schema, control.value);
      if (value !== undefined) parameters[name] = value;
    }
    const declared = (name: string, fallback: string) =>
      parameters[name] ?? this.fields.get(name)?.schema.default ?? fallback;
    return {
      parameters,
      posting_m: parameters.posting_m as number | undefined,
      matcher: declared("matcher", "ncc") as JobChoices["matcher"],
      alignment: declared("alignment", "mapproject") as JobChoices["alignment"],
      subpixel: declared("subpixel", "parabola") as JobChoices["subpixel"],
      tile_px: this.tilePx(parameters.tile_px),
      reference_dtm: this.dtm.value ? Number(this.dtm.value) : undefined,
      stages: this.stageChoice(),
    };
  }
}

/** A reference DTM's lon/lat box, or null when the catalog has none for it. */
function dtmBox(d: ReferenceDtm): LonLatBox | null {
  if (d.lon_min === null || d.lon_max === null || d.lat_min === null || d.lat_max === null) return null;
  return { lonMin: d.lon_min, lonMax: d.lon_max, latMin: d.lat_min, latMax: d.lat_max };
}

/** The DTM that covers most of ``footprint`` (ties: the finer, then the one with fewer
 * voids), with the fraction it covers; null when none covers any of it. */
export function coveringDtm(dtms: ReferenceDtm[], footprint: LonLatBox): { dtm: ReferenceDtm; fraction: number } | null {
  const ranked = dtms.map((dtm) => {
    const box = dtmBox(dtm);
    return { dtm, fraction: box ? coveredFraction(footprint, box) : 0 };
  }).filter((entry) => entry.fraction > 0);
  ranked.sort((a, b) => b.fraction - a.fraction || a.dtm.resolution_x - b.dtm.resolution_x || a.dtm.nodata_fraction - b.dtm.nodata_fraction);
  return ranked[0] ?? null;
}

function field(label: string, control: HTMLElement, hint?: string): HTMLElement {
  return h("div", { class: "field" }, h("label", { for: control.id, title: hint }, label), control);
}
