// The pair page: the two images as tiled viewers with the common footprint, the left window
// drawn or typed, the right one proposed through the cameras (or edited by hand), the
// estimate, the job form, saved ROIs, and submission. URL state: id, lw, rw (x,y,w,h),
// follow, stretch (lstretch, rstretch as low,high) and the job form's keys. Each viewer reads
// out the image position under the pointer, its ground point through the camera and the
// NAC DTMs' height there.
import "ol/ol.css";
import "../styles.css";
import "../ui/header";
import { api } from "../api/endpoints";
import type { Overlap, PairDetail, PointHeight, TileInfo } from "../api/types";
import { CursorReadout, heightText, lonLatText, mapReadout } from "../geo/readout";
import { ringBox } from "../geo/region";
import { ImageViewer, outlineLegend } from "../image/viewer";
import { fromTuple, parseWindowText, toTuple, windowText, type Window } from "../image/window";
import { WindowModel } from "../image/windowModel";
import { numberParam, updateUrl, urlParams } from "../state/url";
import { byId, debounce, errorText, fill, h, reporting, showAlert } from "../ui/dom";
import { bytes, duration, num } from "../ui/format";
import { JobForm } from "./jobForm";
import { RoiList } from "./rois";
import { viewerPanel } from "./viewerPanel";
import { windowFields } from "./windowFields";

type Side = "left" | "right";

/** An image position's ground point and height (on the sphere without a NAC DTM). */
function describeGround([ground]: PointHeight[]): string {
  return `${lonLatText(ground.lon, ground.lat)}, ${heightText(ground, "height", "on the sphere (no NAC DTM here)")}`;
}

class PairPage {
  private readonly models: Record<Side, WindowModel>;
  private readonly viewers: Record<Side, ImageViewer>;
  private readonly form: JobForm;
  private readonly rois: RoiList;
  private proposing = 0;
  private estimating = 0;

  constructor(
    private readonly pair: PairDetail,
    tiles: Record<Side, TileInfo>,
    dtms: Awaited<ReturnType<typeof api.referenceDtms>>,
  ) {
    this.models = {
      left: new WindowModel("left window", tiles.left),
      right: new WindowModel("right window", tiles.right),
    };
    this.viewers = {
      left: new ImageViewer(byId("left-map"), tiles.left, `image:${pair.left_id}`),
      right: new ImageViewer(byId("right-map"), tiles.right, `image:${pair.right_id}`),
    };
    for (const side of ["left", "right"] as const) this.setUpSide(side, tiles[side]);
    const ring = pair.common_footprint?.coordinates[0];
    this.form = new JobForm(byId("job-fields"), dtms, ring?.length ? ringBox(ring) : null, pair.dem_posting_m, () => this.refreshEstimate());
    this.rois = new RoiList(pair.id, byId("rois"), (left, right) => this.useRoi(left, right));
    this.wire();
  }

  private setUpSide(side: Side, info: TileInfo): void {
    const model = this.models[side];
    const viewer = this.viewers[side];
    viewer.attach(model);
    const productId = side === "left" ? this.pair.left_id : this.pair.right_id;
    const readout = new CursorReadout(mapReadout(viewer.map), async ([x, y]: [number, number]) => [await api.ground(productId, x, y)], describeGround);
    viewer.onPointer((pixel) => (pixel ? readout.show(`Pixel ${pixel[0].toFixed(1)}, ${pixel[1].toFixed(1)}`, pixel) : readout.clear()));
    windowFields(byId(`${side}-fields`), side, model);
    const draw = byId<HTMLButtonElement>(`${side}-draw`);
    draw.addEventListener("click", () => viewer.setDrawing(!viewer.drawing));
    viewer.onDrawing((on) => draw.setAttribute("aria-pressed", String(on)));
    byId(`${side}-zoom`).addEventListener("click", () => viewer.fitWindow());
    const key = side === "left" ? "lstretch" : "rstretch";
    const [low, high] = (urlParams().get(key) ?? "").split(",");
    const lowInput = byId<HTMLInputElement>(`${side}-low`);
    const highInput = byId<HTMLInputElement>(`${side}-high`);
    lowInput.value = low || String(info.stretch.low);
    highInput.value = high || String(info.stretch.high);
    const applyStretch = () => {
      const stretch = { low: Number(lowInput.value), high: Number(highInput.value) };
      if (!(stretch.high > stretch.low)) {
        showAlert(`the stretch high (${highInput.value}) must exceed its low (${lowInput.value})`, `${side} image`);
        return;
      }
      viewer.setStretch(stretch);
      updateUrl({ [key]: `${stretch.low},${stretch.high}` });
    };
    lowInput.addEventListener("change", applyStretch);
    highInput.addEventListener("change", applyStretch);
    if (low && high) applyStretch();
    model.onChange((window, origin) => {
      updateUrl({ [side === "left" ? "lw" : "rw"]: window ? windowText(window) : null });
      if (side === "right" && (origin === "map" || origin === "fields")) this.setFollow(false);
      if (side === "left" && origin !== "roi" && this.follow) this.proposeSoon();
      this.refreshEstimate();
      this.refreshSubmit();
    });
  }

  private get follow(): boolean {
    return byId<HTMLInputElement>("follow").checked;
  }

  private setFollow(on: boolean): void {
    byId<HTMLInputElement>("follow").checked = on;
    updateUrl({ follow: on ? null : "0" });
  }

  private wire(): void {
    const params = urlParams();
    if (params.get("follow") === "0") this.setFollow(false);
    byId("follow").addEventListener("change", () => {
      this.setFollow(this.follow);
      if (this.follow) void this.propose();
    });
    byId("propose").addEventListener("click", () => {
      this.setFollow(true);
      void this.propose();
    });
    byId<HTMLFormElement>("job-form").addEventListener("submit", (event) => {
      event.preventDefault();
      void this.submit();
    });
    byId<HTMLFormElement>("roi-form").addEventListener("submit", (event) => {
      event.preventDefault();
      void this.saveRoi();
    });
    const left = parseWindowText(params.get("lw"));
    const right = parseWindowText(params.get("rw"));
    if (right) this.models.right.set(right, "url");
    if (left) this.models.left.set(left, "url");
    if (!left) this.viewers.left.setDrawing(true);
    if (left && !right && this.follow) void this.propose();
    this.refreshSubmit();
    this.refreshEstimate();
  }

  private readonly proposeSoon = debounce(() => void this.propose(), 250);

  /** Ask the server for the right window of the left one (through the cameras). */
  private async propose(): Promise<void> {
    const left = this.models.left.window;
    if (!left || this.models.left.problem()) return;
    const request = ++this.proposing;
    const status = byId("proposal");
    status.textContent = "Proposing the right window…";
    byId("proposal-warning").hidden = true;
    try {
      const proposal = await api.proposeWindow(this.pair.id, toTuple(left));
      if (request !== this.proposing) return;
      this.models.right.set(fromTuple(proposal.right_window), "proposal");
      this.viewers.right.showProjected(fromTuple(proposal.projected_window));
      const score = proposal.score === null ? "" : `, score ${num(proposal.score, 3)}`;
      status.textContent = `Proposed by ${proposal.method}${score}: ${proposal.right_window.join(", ")} (dashed: the left window projected through the cameras, ${proposal.projected_window.join(", ")}).`;
      status.dataset.proposed = windowText(fromTuple(proposal.right_window));
      const warning = byId("proposal-warning");
      warning.hidden = !proposal.warning;
      warning.textContent = proposal.warning ? `⚠ Check the right window: ${proposal.warning}.` : "";
    } catch (error) {
      if (request !== this.proposing) return;
      status.textContent = "";
      showAlert(errorText(error), "Propose the right window");
    }
  }

  private useRoi(left: Window, right: Window | null): void {
    this.setFollow(right === null);
    this.models.left.set(left, "roi");
    if (right) this.models.right.set(right, "roi");
    else void this.propose();
    this.viewers.left.fitWindow();
    this.viewers.right.fitWindow();
  }

  private readonly refreshEstimate = debounce(() => void this.estimate(), 300);

  private async estimate(): Promise<void> {
    const target = byId("estimate");
    const left = this.models.left.window;
    if (!left || this.models.left.problem()) {
      target.textContent = "Draw a window inside the left image to see the estimate.";
      return;
    }
    const request = ++this.estimating;
    try {
      const choices = this.form.choices();
      const right = this.models.right.window;
      const estimate = await api.estimate({
        pair_id: this.pair.id, left_window: toTuple(left), right_window: right && !this.models.right.problem() ? toTuple(right) : undefined,
        posting_m: choices.posting_m, matcher: choices.matcher, alignment: choices.alignment,
        subpixel: choices.subpixel, tile_px: choices.tile_px,
      });
      if (request !== this.estimating) return;
      const tiles = estimate.tiles === 1 ? "one tile" : `${estimate.tiles} tiles of ${choices.tile_px} px`;
      target.textContent = `About ${duration(estimate.seconds)} of processing; DEM of ${estimate.dem_size[0]} × ${estimate.dem_size[1]} cells, about ${bytes(estimate.output_bytes)} of output, ${estimate.points.toLocaleString("en")} points; ${tiles}, peak memory about ${bytes(estimate.peak_memory_bytes)} per process.`;
    } catch (error) {
      if (request === this.estimating) target.textContent = `No estimate: ${errorText(error)}`;
    }
  }

  /** Why the job cannot be submitted now, or null. */
  private submitProblem(): string | null {
    const left = this.models.left.problem();
    if (left) return left;
    return this.models.right.window ? this.models.right.problem() : null;
  }

  private refreshSubmit(): void {
    const problem = this.submitProblem();
    byId("submit-problem").textContent = problem ?? "";
    byId<HTMLButtonElement>("submit-job").disabled = problem !== null;
  }

  private async submit(): Promise<void> {
    const problem = this.submitProblem();
    if (problem) {
      showAlert(problem, "Submit");
      return;
    }
    const button = byId<HTMLButtonElement>("submit-job");
    button.disabled = true;
    try {
      const choices = this.form.choices();
      const right = this.models.right.window;
      const job = await api.submitJob({
        pair_id: this.pair.id,
        left_window: toTuple(this.models.left.window!),
        right_window: right ? toTuple(right) : undefined,
        parameters: choices.parameters,
        reference_dtm: choices.reference_dtm,
        stages: choices.stages,
      });
      window.location.href = `jobs.html?id=${encodeURIComponent(job.id)}`;
    } catch (error) {
      showAlert(errorText(error), "Submit the job");
      button.disabled = false;
    }
  }

  private async saveRoi(): Promise<void> {
    const name = byId<HTMLInputElement>("roi-name").value.trim();
    const left = this.models.left.window;
    if (!left) {
      showAlert("draw the left window first", "Save ROI");
      return;
    }
    await reporting("Save ROI", () => this.rois.save(name, left, this.models.right.window));
  }

  /** Outline the common footprint (image pixel coordinates) on both images; the "whole
   * overlap" button sets the left window to the window covering it. */
  showOverlap(overlap: Overlap): void {
    this.viewers.left.showOverlap(overlap.left as [number, number][]);
    this.viewers.right.showOverlap(overlap.right as [number, number][]);
    const whole = overlap.whole_window;
    const button = byId<HTMLButtonElement>("whole-overlap");
    button.disabled = !whole;
    if (!whole) button.title = "the cameras' footprints do not meet: draw the window by hand";
    button.addEventListener("click", () => {
      if (!whole) return;
      this.viewers.left.setDrawing(false);
      this.models.left.set(fromTuple(whole as [number, number, number, number]), "overlap");
      this.viewers.left.fitWindow();
    });
  }

  /** Settles once the job form has its stage list. */
  formLoaded(): Promise<unknown> {
    return this.form.loaded;
  }

  async loadRois(): Promise<void> {
    await reporting("Saved ROIs", () => this.rois.refresh());
  }
}

function describe(pair: PairDetail): void {
  byId("pair-title").textContent = `Pair ${pair.id}`;
  byId("left-title").textContent = `Left image ${pair.left_id}`;
  byId("right-title").textContent = `Right image ${pair.right_id}`;
  byId("pair-summary").replaceChildren(
    `Score ${num(pair.score, 3)} · B/H ${num(pair.b_over_h, 3)} · convergence ${num(pair.convergence_deg, 1)}° · `,
    `expected precision ${num(pair.expected_precision_m, 3)} m · posting ${num(pair.dem_posting_m, 2)} m · `,
    h("a", { href: `index.html?pair=${pair.id}&status=all` }, "explain the score in the catalog"));
  document.title = `Pair ${pair.id} · OHRC DEM Studio`;
  const verdict = byId("pair-verdict");
  verdict.hidden = pair.candidate;
  if (!pair.candidate) {
    fill(verdict, h("strong", {}, "✗ Rejected pair: "), "it fails the catalog's hard criteria, so a DEM from it is likely to fail or mislead.",
      h("ul", {}, ...pair.rejections.map((reason) => h("li", {}, reason))));
  }
}

async function start(): Promise<void> {
  const id = numberParam(urlParams(), "id");
  if (id === null) {
    showAlert("this page needs a pair: open one from the catalog (pair.html?id=N)", "Pair");
    return;
  }
  byId("viewers").append(viewerPanel("left"), viewerPanel("right"));
  byId("viewers").after(outlineLegend());
  const pair = await api.pair(id);
  describe(pair);
  const [left, right, dtms] = await Promise.all([api.tiles(pair.left_id), api.tiles(pair.right_id), api.referenceDtms()]);
  const page = new PairPage(pair, { left, right }, dtms);
  await Promise.all([page.loadRois(), page.formLoaded(), reporting("Common footprint", async () => {
    page.showOverlap(await api.overlap(id));
  })]);
  document.body.dataset.ready = "true";
}

void reporting("Pair", start);
