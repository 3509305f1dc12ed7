// The job list: newest first, each row with its state, stage and progress, updated live.
import type { Job } from "../api/types";
import { h } from "../ui/dom";
import { percent, utc } from "../ui/format";

/** The first block of a job id, enough to tell jobs apart in a list. */
export const shortJobId = (id: string): string => id.split("-")[0];

export function stateBadge(state: string): HTMLElement {
  return h("span", { class: `state state-${state}`, "data-state": state }, state);
}

export function progressBar(fraction: number, label: string): HTMLElement {
  return h("progress", { max: "1", value: String(fraction), "aria-label": label, title: percent(fraction) });
}

/** The table row of one job (a link opens its detail). */
export function jobRow(job: Job, selected: boolean): HTMLTableRowElement {
  return h("tr", { "data-job": job.id, class: selected ? "selected" : null },
    h("td", {}, h("a", { href: `jobs.html?id=${encodeURIComponent(job.id)}`, "aria-label": `Job ${job.id}` }, shortJobId(job.id))),
    h("td", {}, stateBadge(job.state)),
    h("td", {}, job.stage ?? "–"),
    h("td", {}, progressBar(job.progress, `Progress of job ${shortJobId(job.id)}`), " ", percent(job.progress)),
    h("td", {}, job.kind === "mosaic" ? `mosaic ${job.name ?? ""}`.trim()
      : job.pair_id === null ? "–" : h("a", { href: `pair.html?id=${job.pair_id}` }, `pair ${job.pair_id}`)),
    h("td", {}, utc(job.created_at)));
}

export function jobTableHead(): HTMLTableSectionElement {
  return h("thead", {}, h("tr", {}, ...["Job", "State", "Stage", "Progress", "Pair or mosaic", "Created"].map((t) => h("th", { scope: "col" }, t))));
}
