// One job in detail: state and progress, cancel and retry, the stage timeline, each stage's
// figures, the log tail and the artifacts to download.
import type { Artifact, JobDetail, JobStage } from "../api/types";
import { h } from "../ui/dom";
import { bytes, duration, percent, utc } from "../ui/format";
import { progressBar, stateBadge } from "./list";
import { FINISHED } from "./stream";

export interface DetailActions {
  cancel: () => void;
  retry: () => void;
}

/** A figure's value as text: numbers to 4 significant digits, lists and objects as JSON. */
export function figureText(value: unknown): string {
  if (typeof value === "number") return Number.isInteger(value) ? String(value) : value.toPrecision(4);
  if (value === null || value === undefined) return "–";
  if (typeof value === "object") {
    const text = JSON.stringify(value, (_, v) => (typeof v === "number" && !Number.isInteger(v) ? Number(v.toPrecision(4)) : v));
    return text.length > 160 ? `${text.slice(0, 157)}…` : text;
  }
  return String(value);
}

export function jobHeader(job: JobDetail, actions: DetailActions): HTMLElement {
  const cancel = h("button", { type: "button", id: "cancel-job", class: "danger", disabled: FINISHED.includes(job.state),
    "aria-label": `Cancel job ${job.id}` }, job.cancel_requested ? "Cancelling…" : "Cancel");
  const retry = h("button", { type: "button", id: "retry-job", disabled: !(job.state === "failed" || job.state === "cancelled"),
    "aria-label": `Retry job ${job.id}` }, "Retry");
  cancel.addEventListener("click", actions.cancel);
  retry.addEventListener("click", actions.retry);
  const facts: [string, Node | string][] = [
    ["State", stateBadge(job.state)],
    ["Progress", h("span", {}, progressBar(job.progress, "Job progress"), ` ${percent(job.progress)}`)],
    ["Stage", job.stage ?? "–"],
    ["Pair", job.pair_id === null ? "–" : h("a", { href: `pair.html?id=${job.pair_id}` }, `pair ${job.pair_id}`)],
    ["Kind", job.kind === "mosaic" ? `mosaic ${job.name ?? ""}`.trim() : "stereo"],
    ["Left", job.left_id ?? "–"],
    ["Right", job.right_id ?? "–"],
    ["Stages", job.selection ?? "all"],
    ["Created", utc(job.created_at)],
    ["Started", utc(job.started_at)],
    ["Finished", utc(job.finished_at)],
    ["Attempts", String(job.attempts)],
  ];
  if (job.dask_dashboard) facts.push(["Dask dashboard", h("a", { href: job.dask_dashboard, target: "_blank", rel: "noopener" }, job.dask_dashboard)]);
  return h("section", { "aria-label": "Job state" },
    h("h2", {}, `Job ${job.id}`),
    job.error_message ? h("p", { class: "alert", role: "status" }, `Failed in ${job.error_stage ?? "a stage"}: ${job.error_message}`) : null,
    h("div", { class: "detail-actions" }, cancel, retry,
      job.state === "succeeded" ? h("a", { class: "button", id: "review-job", href: `review.html?job=${encodeURIComponent(job.id)}` }, "Review") : null),
    h("dl", { class: "facts" }, ...facts.flatMap(([term, value]) => [h("dt", {}, term), h("dd", {}, value)])));
}

export function timeline(stages: JobStage[]): HTMLElement {
  return h("section", { "aria-label": "Stage timeline" }, h("h3", {}, "Stages"),
    h("ol", { class: "timeline" }, ...stages.map((stage) => h("li", { class: `stage-${stage.state.replace(" ", "-")}`, "data-stage": stage.name },
      h("strong", {}, stage.name),
      h("span", { class: `stage-${stage.state.replace(" ", "-")}` }, stage.state),
      progressBar(stage.fraction, `Progress of stage ${stage.name}`),
      h("span", {}, duration(stage.seconds))))));
}

export function figures(stages: JobStage[]): HTMLElement {
  const done = stages.filter((stage) => stage.figures && Object.keys(stage.figures).length);
  const summary = h("summary", {}, h("h3", {}, "Raw figures of every stage"));
  if (!done.length) return h("details", { "aria-label": "Figures", id: "raw-figures" }, summary, h("p", { class: "note" }, "No stage has finished yet."));
  return h("details", { "aria-label": "Figures", id: "raw-figures" }, summary,
    ...done.map((stage) => h("table", { class: "figures", "data-stage": stage.name },
      h("caption", {}, stage.name),
      h("tbody", {}, ...Object.entries(stage.figures!).map(([name, value]) =>
        h("tr", {}, h("th", { scope: "row" }, name), h("td", {}, figureText(value))))))));
}

export function artifactList(artifacts: Artifact[]): HTMLElement {
  return h("details", { "aria-label": "Artifacts", id: "all-files" }, h("summary", {}, h("h3", {}, `All files (${artifacts.length})`)),
    artifacts.length
      ? h("ul", { class: "artifacts" }, ...artifacts.map((a) => h("li", {},
          h("a", { href: a.url, download: a.path.split("/").pop(), "data-path": a.path }, a.path), ` ${bytes(a.size)}`)))
      : h("p", { class: "note" }, "No finished files yet."));
}
