// The markup of one image panel of the pair page: title, tools (draw, zoom, stretch; on the
// left also the whole overlap, on the right the proposal from the left window), the viewer
// and the window fields' place.
import { h } from "../ui/dom";

type Side = "left" | "right";

export function viewerPanel(side: Side): HTMLElement {
  const Side = side === "left" ? "Left" : "Right";
  const proposalTools = side === "right"
    ? [h("button", { type: "button", id: "propose", "aria-label": "Propose the right window from the left one through the cameras" }, "Propose from left"),
       h("input", { type: "checkbox", id: "follow", checked: true }),
       h("label", { for: "follow" }, "Follows the left window")]
    : [h("button", { type: "button", id: "whole-overlap", disabled: true,
        "aria-label": "Set the left window to the pair's whole common footprint (a tiled job)" }, "Whole overlap")];
  return h("section", { class: "viewer", "aria-labelledby": `${side}-title` },
    h("h3", { id: `${side}-title` }, `${Side} image`),
    h("div", { class: "toolbar", role: "toolbar", "aria-label": `${Side} image tools` },
      h("button", { type: "button", id: `${side}-draw`, "aria-pressed": "false", "aria-label": `Draw the ${side} window by dragging on the image` }, "Draw window"),
      h("button", { type: "button", id: `${side}-zoom`, "aria-label": `Zoom to the ${side} window` }, "Zoom to window"),
      ...proposalTools,
      h("label", { for: `${side}-low` }, "Stretch"),
      h("input", { type: "number", id: `${side}-low`, min: "0", max: "255", step: "1", "aria-label": `${Side} image stretch low (DN)` }),
      h("input", { type: "number", id: `${side}-high`, min: "0", max: "255", step: "1", "aria-label": `${Side} image stretch high (DN)` })),
    h("div", { id: `${side}-map`, class: "map", tabindex: "0",
      "aria-label": `${Side} image: arrow keys pan, + and - zoom; drag the window to move it, its edges to resize it` }),
    h("div", { id: `${side}-fields` }),
    side === "right" ? h("p", { id: "proposal", class: "note", "aria-live": "polite" }) : null,
    side === "right" ? h("p", { id: "proposal-warning", class: "warning", role: "status", hidden: true }) : null);
}
