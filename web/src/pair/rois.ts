// Saved regions of interest of a pair: listed with their windows, reusable (both windows set
// from the ROI) and deletable; the current windows are saved under a name.
import { api } from "../api/endpoints";
import type { Roi } from "../api/types";
import { fromTuple, toTuple, windowText, type Window } from "../image/window";
import { fill, h, reporting } from "../ui/dom";

export class RoiList {
  constructor(
    private readonly pairId: number,
    private readonly list: HTMLElement,
    private readonly use: (left: Window, right: Window | null) => void,
  ) {}

  async refresh(): Promise<void> {
    const rois = await api.rois(this.pairId);
    if (!rois.length) {
      fill(this.list, h("li", { class: "note" }, "No saved ROI yet."));
      return;
    }
    fill(this.list, ...rois.map((roi) => this.item(roi)));
  }

  private item(roi: Roi): HTMLElement {
    const left = fromTuple(roi.left_window);
    const right = roi.right_window ? fromTuple(roi.right_window) : null;
    const useButton = h("button", { type: "button", "aria-label": `Use ROI ${roi.name}` }, "Use");
    useButton.addEventListener("click", () => this.use(left, right));
    const remove = h("button", { type: "button", class: "danger", "aria-label": `Delete ROI ${roi.name}` }, "Delete");
    remove.addEventListener("click", () => void reporting(`Delete ROI ${roi.name}`, async () => {
      await api.deleteRoi(this.pairId, roi.id);
      await this.refresh();
    }));
    return h("li", { "data-roi": roi.id },
      h("span", {}, h("strong", {}, roi.name), ` left ${windowText(left)}`, right ? ` · right ${windowText(right)}` : ""),
      useButton, remove);
  }

  /** Save the windows under ``name``; the server's message on failure. */
  async save(name: string, left: Window, right: Window | null): Promise<void> {
    await api.saveRoi(this.pairId, { name, left_window: toTuple(left), right_window: right ? toTuple(right) : null });
    await this.refresh();
  }
}
