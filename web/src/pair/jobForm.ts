// The job parameter form of the pair page: DEM posting, matcher, reference DTM, the stages to
// run (listed by the server, GET /api/stages) and any other pipeline parameter as JSON. Its
// values live in the URL (posting, matcher, dtm, first, last, params) and become the body of
// POST /api/jobs.
import { pipelineStages, type PipelineStage } from "../api/endpoints";
import type { ReferenceDtm } from "../api/types";
import { updateUrl, urlParams } from "../state/url";
import { h, reporting } from "../ui/dom";

export const MATCHERS = [
  { value: "ncc", label: "NCC block matching" },
  { value: "sgbm", label: "Semi-global (OpenCV SGBM)" },
];

export interface JobChoices {
  parameters: Record<string, unknown>;
  reference_dtm?: number;
  stages?: string;
  posting_m?: number;
  matcher: string;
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

/** Other parameters from their JSON text: an object, or an error naming what to fix. */
export function extraParameters(text: string): Record<string, unknown> {
  if (!text.trim()) return {};
  let value: unknown;
  try {
    value = JSON.parse(text);
  } catch (error) {
    throw new Error(`other parameters are not JSON: ${(error as Error).message}`);
  }
  if (value === null || typeof value !== "object" || Array.isArray(value)) {
    throw new Error('other parameters must be a JSON object, e.g. {"min_ncc": 0.6}');
  }
  return value as Record<string, unknown>;
}

export class JobForm {
  private readonly posting: HTMLInputElement;
  private readonly matcher: HTMLSelectElement;
  private readonly dtm: HTMLSelectElement;
  private readonly first: HTMLSelectElement;
  private readonly last: HTMLSelectElement;
  private readonly extra: HTMLTextAreaElement;
  private stages: string[] = [];

  /** Settles once the stage list has been shown (or its error reported). */
  readonly loaded: Promise<unknown>;

  constructor(container: HTMLElement, dtms: ReferenceDtm[], defaultPosting: number, changed: () => void) {
    const params = urlParams();
    this.posting = h("input", { type: "number", id: "posting", min: "0.05", step: "0.05", value: params.get("posting") ?? "",
      placeholder: defaultPosting.toFixed(2), "aria-describedby": "posting-hint" });
    this.matcher = h("select", { id: "matcher" }, ...MATCHERS.map((m) => h("option", { value: m.value, selected: params.get("matcher") === m.value }, m.label)));
    this.dtm = h("select", { id: "reference-dtm" }, h("option", { value: "" }, "none"),
      ...dtms.map((d) => h("option", { value: d.id, selected: params.get("dtm") === String(d.id), title: d.path },
        `${d.path.split("/").pop()} (${d.resolution_x.toFixed(1)} m, ${(d.nodata_fraction * 100).toFixed(0)} % void)`)));
    this.first = h("select", { id: "first-stage" });
    this.last = h("select", { id: "last-stage" });
    this.extra = h("textarea", { id: "extra-parameters", spellcheck: "false", placeholder: '{"min_ncc": 0.6}' }, params.get("params") ?? "");
    const field = (label: string, control: HTMLElement) => h("div", { class: "field" }, h("label", { for: control.id }, label), control);
    container.append(
      h("div", { class: "form-grid" },
        field("DEM posting (m)", this.posting),
        field("Matcher", this.matcher),
        field("Reference DTM", this.dtm),
        field("First stage", this.first),
        field("Last stage", this.last)),
      h("p", { class: "note", id: "posting-hint" }, `Empty posting: the pair's expected posting, ${defaultPosting.toFixed(2)} m.`),
      field("Other pipeline parameters (JSON object)", this.extra),
    );
    const save = () => {
      updateUrl({ posting: this.posting.value, matcher: this.matcher.value === "ncc" ? null : this.matcher.value,
        dtm: this.dtm.value, first: this.first.value === this.stages[0] ? null : this.first.value,
        last: this.last.value === this.stages[this.stages.length - 1] ? null : this.last.value, params: this.extra.value.trim() });
      changed();
    };
    for (const control of [this.posting, this.matcher, this.dtm, this.first, this.last, this.extra]) control.addEventListener("change", save);
    this.loaded = reporting("Pipeline stages", async () => this.showStages(await pipelineStages()));
  }

  /** Fill the first and last stage choices (the URL's, else the whole pipeline). */
  private showStages(stages: PipelineStage[]): void {
    const params = urlParams();
    this.stages = stages.map((stage) => stage.name);
    const options = (chosen: string | undefined) => stages.map((stage) =>
      h("option", { value: stage.name, selected: chosen === stage.name, title: stage.description }, stage.name));
    this.first.replaceChildren(...options(params.get("first") ?? this.stages[0]));
    this.last.replaceChildren(...options(params.get("last") ?? this.stages[this.stages.length - 1]));
  }

  /** The chosen stage range: undefined for the whole pipeline, also before the list has come
   * when the URL names no stage; an Error while a named range cannot be checked yet. */
  private stageChoice(): string | undefined {
    if (this.stages.length > 0) return stageRange(this.stages, this.first.value, this.last.value);
    const params = urlParams();
    if (!params.get("first") && !params.get("last")) return undefined;
    throw new Error("the pipeline's stages have not arrived yet (GET /api/stages): wait a moment, or reload the page");
  }

  /** The form's choices; throws an Error naming the field to fix. */
  choices(): JobChoices {
    const parameters = extraParameters(this.extra.value);
    const text = this.posting.value.trim();
    const posting = text === "" ? undefined : Number(text);
    if (posting !== undefined && !(posting > 0)) throw new Error("the DEM posting must be a positive number of metres");
    if (posting !== undefined) parameters.posting_m = posting;
    if (this.matcher.value !== "ncc") parameters.matcher = this.matcher.value;
    return {
      parameters,
      posting_m: posting,
      matcher: this.matcher.value,
      reference_dtm: this.dtm.value ? Number(this.dtm.value) : undefined,
      stages: this.stageChoice(),
    };
  }
}
