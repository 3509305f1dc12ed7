// The jobs page: every job with live state and progress, and the job of ?id= in detail
// (timeline, tiles, figures, log tail, artifacts, cancel, retry). URL state: id, state (filter).
import "../styles.css";
import "../ui/header";
import { api, jobLogTail } from "../api/endpoints";
import type { Job, JobDetail } from "../api/types";
import { updateUrl, urlParams } from "../state/url";
import { byId, errorText, fill, h, reporting, showAlert } from "../ui/dom";
import { artifactList, figures, jobHeader, timeline } from "./detail";
import { results } from "./results";
import { jobRow, jobTableHead } from "./list";
import { tileGrids } from "./tileGrid";
import { FINISHED, JobStreams } from "./stream";

const POLL_MS = 3000;
const DETAIL_REFRESH_MS = 1000;
const STATES = ["queued", "running", "succeeded", "failed", "cancelled"];

class JobsPage {
  private readonly streams = new JobStreams();
  private jobs: Job[] = [];
  private readonly selected = urlParams().get("id");
  private pollTimer: number | undefined;
  private detailTimer: number | undefined;
  private lastDetail = 0;

  constructor() {
    const filter = byId<HTMLSelectElement>("state-filter");
    fill(filter, h("option", { value: "" }, "all"), ...STATES.map((s) => h("option", { value: s, selected: urlParams().get("state") === s }, s)));
    filter.addEventListener("change", () => {
      updateUrl({ state: filter.value });
      void this.loadList();
    });
    window.addEventListener("pagehide", () => this.streams.closeAll());
  }

  async loadList(): Promise<void> {
    window.clearTimeout(this.pollTimer);
    const state = urlParams().get("state");
    const page = await api.jobs({ limit: 100, state: state || undefined });
    this.jobs = page.items;
    const body = h("tbody", {}, ...this.jobs.map((job) => jobRow(job, job.id === this.selected)));
    const table = byId<HTMLTableElement>("job-table");
    table.replaceChildren(h("caption", {}, `${page.total} job(s)`), jobTableHead(), body);
    table.dataset.loaded = String(this.jobs.length);
    let unwatched = false;
    for (const job of this.jobs) {
      if (FINISHED.includes(job.state) || job.id === this.selected) continue;
      const watched = this.streams.watch(job.id, { job: (update) => this.updateRow(update), end: () => void this.loadList() });
      unwatched ||= !watched;
    }
    if (unwatched) this.pollTimer = window.setTimeout(() => void reporting("Jobs", () => this.loadList()), POLL_MS);
  }

  private updateRow(job: Job): void {
    const row = document.querySelector(`#job-table tr[data-job="${CSS.escape(job.id)}"]`);
    row?.replaceWith(jobRow(job, job.id === this.selected));
  }

  async loadDetail(): Promise<void> {
    const id = this.selected;
    const target = byId("job-detail");
    if (!id) {
      fill(target, h("p", { class: "note" }, "Choose a job in the list to see its stages, figures, log and files."));
      return;
    }
    const job = await api.job(id);
    this.renderDetail(job);
    await this.loadFiles(id);
    if (!FINISHED.includes(job.state)) {
      this.streams.watch(id, {
        job: (update) => {
          this.updateRow(update);
          this.refreshDetailSoon();
        },
        end: () => void reporting(`Job ${id}`, async () => {
          this.renderDetail(await api.job(id));
          await this.loadFiles(id);
          await this.loadList();
        }),
      }, true);
    }
  }

  private renderDetail(job: JobDetail): void {
    this.lastDetail = Date.now();
    document.title = `Job ${job.id.split("-")[0]} (${job.state}) · OHRC DEM Studio`;
    const target = byId("job-detail");
    target.dataset.state = job.state;
    fill(byId("job-summary"), jobHeader(job, {
      cancel: () => void this.act(job.id, "cancel"),
      retry: () => void this.act(job.id, "retry"),
    }));
    fill(byId("job-timeline"), timeline(job.stages));
    fill(byId("job-figures"), figures(job.stages));
  }

  /** Re-read the detail at most once a DETAIL_REFRESH_MS while events arrive. */
  private refreshDetailSoon(): void {
    if (this.detailTimer !== undefined) return;
    const wait = Math.max(0, DETAIL_REFRESH_MS - (Date.now() - this.lastDetail));
    this.detailTimer = window.setTimeout(() => {
      this.detailTimer = undefined;
      const id = this.selected!;
      void reporting(`Job ${id}`, async () => {
        this.renderDetail(await api.job(id));
        await Promise.all([this.loadLog(id), this.loadTiles(id)]);
      });
    }, wait);
  }

  private async loadFiles(id: string): Promise<void> {
    const [artifacts, job] = await Promise.all([api.artifacts(id), api.job(id)]);
    fill(byId("job-results"), results(job, artifacts));
    fill(byId("job-artifacts"), artifactList(artifacts));
    await Promise.all([this.loadLog(id), this.loadTiles(id)]);
  }

  private async loadTiles(id: string): Promise<void> {
    fill(byId("job-tiles"), tileGrids(await api.jobTiles(id)));
  }

  private async loadLog(id: string): Promise<void> {
    const log = byId("job-log");
    const atBottom = log.scrollTop + log.clientHeight >= log.scrollHeight - 4;
    log.textContent = (await jobLogTail(id)) || "(the log is empty until the job starts)";
    if (atBottom) log.scrollTop = log.scrollHeight;
  }

  private async act(id: string, action: "cancel" | "retry"): Promise<void> {
    try {
      const job = action === "cancel" ? await api.cancelJob(id) : await api.retryJob(id);
      showAlert("");
      this.updateRow(job);
      await this.loadDetail();
    } catch (error) {
      showAlert(errorText(error), `${action === "cancel" ? "Cancel" : "Retry"} job ${id}`);
    }
  }
}

const page = new JobsPage();
void Promise.all([reporting("Jobs", () => page.loadList()), reporting("Job", () => page.loadDetail())]).then(() => {
  document.body.dataset.ready = "true";
});
