// The tiles of a job's tiled stages (stereo, triangulate, grid) as grids that fill in while
// the job runs (GET /api/jobs/{id}/tiles): each tile a rectangle of its core window in left
// chip pixels, drawn by state with a fill and a pattern (done solid, running striped,
// pending hollow, failed crossed), a tooltip naming the tile and its window, and counts.
import type { Schemas } from "../api/types";
import { h, svgNode } from "../ui/dom";

export type TiledStage = Schemas["TiledStageOut"];
type TileState = TiledStage["tiles"][number]["state"];

const STATES: Record<TileState, { text: string; fill: string }> = {
  done: { text: "done", fill: "#3ecf8e" },
  running: { text: "running", fill: "url(#tile-running)" },
  pending: { text: "pending", fill: "none" },
  failed: { text: "failed twice", fill: "url(#tile-failed)" },
};
const GRID_PX = 220;

/** Striped (running) and crossed (failed) fills, defined once for the grids and the legend. */
function patterns(): SVGSVGElement {
  const defs = svgNode("defs", {});
  const running = svgNode("pattern", { id: "tile-running", width: 6, height: 6, patternUnits: "userSpaceOnUse", patternTransform: "rotate(45)" });
  running.append(svgNode("rect", { width: 6, height: 6, fill: "#1b2129" }), svgNode("rect", { width: 3, height: 6, fill: "#4fb3ff" }));
  const failed = svgNode("pattern", { id: "tile-failed", width: 8, height: 8, patternUnits: "userSpaceOnUse" });
  failed.append(svgNode("rect", { width: 8, height: 8, fill: "#ff6b6b" }),
    svgNode("path", { d: "M0 0L8 8M8 0L0 8", stroke: "#12161c", "stroke-width": 1.5 }));
  defs.append(running, failed);
  const holder = svgNode("svg", { width: 0, height: 0, "aria-hidden": "true", class: "tile-patterns" });
  holder.append(defs);
  return holder;
}

/** The stage's tiles in words: "4 of 6 done, 1 running, 1 failed twice". */
export function tileCounts(stage: TiledStage): string {
  const n = (state: TileState) => stage.tiles.filter((tile) => tile.state === state).length;
  const parts = [`${n("done")} of ${stage.tiles.length} done`];
  for (const state of ["running", "failed"] as const) if (n(state)) parts.push(`${n(state)} ${STATES[state].text}`);
  return parts.join(", ");
}

/** One stage's grid: an SVG scaled so the chip's longer side is GRID_PX wide. */
function stageGrid(stage: TiledStage): HTMLElement {
  const width = Math.max(...stage.tiles.map((t) => t.window[0] + t.window[2]));
  const height = Math.max(...stage.tiles.map((t) => t.window[1] + t.window[3]));
  const scale = GRID_PX / Math.max(width, height);
  const svg = svgNode("svg", { viewBox: `0 0 ${width} ${height}`, width: Math.round(width * scale), height: Math.round(height * scale),
    role: "img", "aria-label": `Tiles of the ${stage.stage} stage: ${tileCounts(stage)}` });
  for (const tile of stage.tiles) {
    const [x, y, w, t] = tile.window;
    const rect = svgNode("rect", { x, y, width: w, height: t, fill: STATES[tile.state].fill, stroke: "#98a4b3",
      "stroke-width": 1 / scale, "data-tile": tile.id, "data-state": tile.state });
    rect.append(svgNode("title", {}, `${tile.id}: ${STATES[tile.state].text} (x ${x}, y ${y}, ${w} × ${t} px)`));
    svg.append(rect);
  }
  return h("figure", { class: "tile-grid", "data-stage": stage.stage, "data-state": stage.state },
    svg, h("figcaption", {}, h("strong", {}, stage.stage), ` ${tileCounts(stage)}`));
}

function legend(): HTMLElement {
  return h("div", { class: "legend", "aria-label": "Legend of the tile states" }, h("span", { class: "legend-title" }, "Tiles:"),
    ...(Object.keys(STATES) as TileState[]).map((state) => {
      const swatch = svgNode("svg", { width: 14, height: 14, "aria-hidden": "true" });
      swatch.append(svgNode("rect", { x: 0.5, y: 0.5, width: 13, height: 13, fill: STATES[state].fill, stroke: "#98a4b3" }));
      return h("span", { class: "legend-entry" }, swatch, ` ${STATES[state].text}`);
    }));
}

/** The grids of every tiled stage that started; nothing for a job that has none yet. */
export function tileGrids(stages: TiledStage[]): HTMLElement | null {
  if (!stages.length) return null;
  return h("section", { "aria-label": "Tiles", id: "tile-grids" }, patterns(), h("h3", {}, "Tiles"),
    h("p", { class: "note" }, "Each tiled stage's tiles over the left window (a tile's tooltip gives its window)."),
    h("div", { class: "tile-grids" }, ...stages.map(stageGrid)), legend());
}
