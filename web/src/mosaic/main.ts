// The mosaic builder page: tick finished DEMs (GET /api/dems), order them by priority with
// labelled move up / move down buttons, choose the NAC DTM beneath them, the blending length,
// posting and name, queue the mosaic job (POST /api/mosaics), follow its progress, and open
// its result on the review page once it has succeeded.
import "../styles.css";
import "./mosaic.css";
import "../ui/header";
import { api } from "../api/endpoints";
import type { Job } from "../api/types";
import { progressBar, shortJobId, stateBadge } from "../jobs/list";
import { FINISHED, JobStreams } from "../jobs/stream";
import { type Dem, demApi } from "../review/api";
import { byId, errorText, fill, h, reporting, showAlert } from "../ui/dom";
import { num, percent } from "../ui/format";
import {
  defaultName,
  jobLink,
  type MosaicField,
  type MosaicFields,
  move,
  mosaicRequest,
  problems,
  reviewLink,
  splitDems,
  toggle,
} from "./model";

/** The control each field's problem marks (aria-invalid). */
const FIELD_CONTROLS: Record<MosaicField, string> = {
  name: "mosaic-name", dems: "dem-table", blend_px: "blend-px", posting_m: "posting-m",
};

class MosaicPage {
  private order: string[] = [];
  private blendable: Dem[] = [];
  private readonly streams = new JobStreams();

  constructor(dems: Dem[]) {
    this.setDems(dems);
    const { dtms } = splitDems(dems);
    fill(byId("reference-dtm"), h("option", { value: "" }, "none"),
      ...dtms.map((dtm) => h("option", { value: dtm.id }, `${dtm.label} (${num(dtm.posting_m)} m)`)));
    byId<HTMLInputElement>("mosaic-name").value = defaultName(new Date());
    byId<HTMLFormElement>("mosaic-form").addEventListener("submit", (event) => {
      event.preventDefault();
      void this.submit();
    });
    window.addEventListener("pagehide", () => this.streams.closeAll());
  }

  private setDems(dems: Dem[]): void {
    this.blendable = splitDems(dems).blendable;
    const known = new Set(this.blendable.map((dem) => dem.id));
    this.order = this.order.filter((id) => known.has(id));
    this.renderTable();
    this.renderOrder();
  }

  private label(id: string): string {
    return this.blendable.find((dem) => dem.id === id)?.label ?? id;
  }

  private renderTable(): void {
    const table = byId<HTMLTableElement>("dem-table");
    if (!this.blendable.length) {
      fill(table, h("caption", {}, "No finished DEM yet: run a job from a pair page first."));
      return;
    }
    const head = h("thead", {}, h("tr", {}, ...["Use", "DEM", "Size (cells)", "Posting (m)"].map((t) => h("th", { scope: "col" }, t))));
    const rows = this.blendable.map((dem, index) => {
      const box = h("input", { type: "checkbox", id: `pick-${index}`, "data-dem": dem.id, checked: this.order.includes(dem.id) });
      box.addEventListener("change", () => {
        this.order = toggle(this.order, dem.id, box.checked);
        this.renderOrder();
      });
      return h("tr", { "data-dem": dem.id },
        h("td", {}, box),
        h("td", { class: "dem-label" }, h("label", { for: box.id }, dem.label)),
        h("td", {}, `${dem.width} × ${dem.height}`),
        h("td", {}, num(dem.posting_m)));
    });
    table.replaceChildren(h("caption", {}, `${this.blendable.length} DEM(s)`), head, h("tbody", {}, ...rows));
  }

  /** The priority list; ``focus`` puts the keyboard focus back on a moved DEM's button. */
  private renderOrder(focus?: { id: string; step: number }): void {
    const list = byId("priority-list");
    if (!this.order.length) {
      fill(list, h("li", { class: "note" }, "Tick DEMs in the table to blend them."));
      return;
    }
    fill(list, ...this.order.map((id, index) => {
      const label = this.label(id);
      const button = (step: number, text: string, disabled: boolean) => {
        const control = h("button", { type: "button", "data-step": step, disabled,
          "aria-label": `Move ${label} ${step < 0 ? "up" : "down"}` }, text);
        control.addEventListener("click", () => {
          this.order = move(this.order, id, step);
          this.renderOrder({ id, step });
        });
        return control;
      };
      return h("li", { "data-dem": id },
        h("span", { class: "rank" }, `${index + 1}.`),
        h("span", { class: "dem-label" }, label),
        button(-1, "↑ Up", index === 0),
        button(1, "↓ Down", index === this.order.length - 1));
    }));
    if (focus) {
      const item = list.querySelector(`li[data-dem="${CSS.escape(focus.id)}"]`);
      const buttons = [...(item?.querySelectorAll<HTMLButtonElement>("button") ?? [])];
      (buttons.find((b) => b.dataset.step === String(focus.step) && !b.disabled) ?? buttons.find((b) => !b.disabled))?.focus();
    }
  }

  private fields(): MosaicFields {
    return {
      name: byId<HTMLInputElement>("mosaic-name").value,
      order: this.order,
      reference: byId<HTMLSelectElement>("reference-dtm").value,
      blendPx: byId<HTMLInputElement>("blend-px").value,
      posting: byId<HTMLInputElement>("posting-m").value,
    };
  }

  /** Mark the fields at fault and say why; true when the form has no problem. */
  private check(fields: MosaicFields): boolean {
    const found = problems(fields);
    for (const [field, control] of Object.entries(FIELD_CONTROLS)) {
      byId(control).setAttribute("aria-invalid", String(found.some((problem) => problem.field === field)));
    }
    byId("form-problem").textContent = found.map((problem) => problem.message).join("; ");
    return found.length === 0;
  }

  private async submit(): Promise<void> {
    const fields = this.fields();
    if (!this.check(fields)) return;
    const button = byId<HTMLButtonElement>("submit-mosaic");
    button.disabled = true;
    try {
      const job = await api.submitMosaic(mosaicRequest(fields));
      showAlert("");
      this.showJob(job);
      this.streams.watch(job.id, { job: (update) => this.showJob(update), end: () => void this.refresh(job.id) }, true);
    } catch (error) {
      showAlert(errorText(error), "Queue the mosaic");
    } finally {
      button.disabled = false;
    }
  }

  private async refresh(jobId: string): Promise<void> {
    await reporting("Mosaic job", async () => {
      const job = await api.job(jobId);
      this.showJob(job);
      if (job.state === "succeeded") this.setDems(await demApi.dems());
    });
  }

  private showJob(job: Job): void {
    const result = byId("mosaic-result");
    result.hidden = false;
    result.dataset.job = job.id;
    result.dataset.state = job.state;
    const link = h("a", { id: "mosaic-job-link", href: jobLink(job.id), "aria-label": `Job ${job.id} on the jobs page` }, shortJobId(job.id));
    let outcome: HTMLElement | null = null;
    if (job.state === "succeeded") {
      outcome = h("a", { id: "review-mosaic", class: "button primary", href: reviewLink(job.id) }, "Review the mosaic");
    } else if (job.state === "failed" || job.state === "cancelled") {
      outcome = h("span", { class: "problem", role: "status" }, job.error_message ?? job.state);
    }
    fill(result,
      h("h3", {}, `Mosaic ${job.name ?? ""}`),
      h("p", {}, "Job ", link, stateBadge(job.state), progressBar(job.progress, "Progress of the mosaic job"),
        percent(job.progress), FINISHED.includes(job.state) ? null : h("span", { class: "note" }, job.stage ?? "waiting for a worker")),
      outcome ? h("p", {}, outcome) : null);
  }
}

async function start(): Promise<void> {
  new MosaicPage(await demApi.dems());
}

void reporting("Mosaic builder", start).then(() => {
  document.body.dataset.ready = "true";
});
