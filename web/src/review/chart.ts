// The profile chart, plain SVG: heights along the line on top (OHRC DEM red, NAC reference
// green), the difference DEM - reference below, both against distance (m). Colours and
// fonts are attributes, not style-sheet rules, so that the PNG export draws the same.
import type { ProfileResult } from "./api";
import { SVG_NS, svgNode as el } from "../ui/dom";
import { extentOf, linearScale, seriesPath, ticks } from "./scale";

export const CHART_COLORS = { dem: "#e53935", reference: "#43a047", difference: "#4fb3ff" };
const WIDTH = 760;
const TOP = { y: 10, height: 190 };
const BOTTOM = { y: 240, height: 110 };
const LEFT = 64;
const RIGHT = 12;
const HEIGHT = BOTTOM.y + BOTTOM.height + 34;
const LEGEND_Y = TOP.y + TOP.height + 22;

const label = (value: number) => String(Number(value.toPrecision(6)));

interface Panel {
  y: number;
  height: number;
  title: string;
  series: { name: string; values: (number | null)[]; color: string }[];
}

function drawPanel(svg: SVGSVGElement, panel: Panel, distances: number[], sx: (v: number) => number, xTicks: number[]): void {
  const [low, high] = extentOf(panel.series.flatMap((s) => s.values));
  const sy = linearScale([low, high], [panel.y + panel.height, panel.y]);
  svg.append(el("rect", { x: LEFT, y: panel.y, width: WIDTH - LEFT - RIGHT, height: panel.height, fill: "#0b0f14", stroke: "#323c48" }));
  for (const value of ticks(low, high, 4)) {
    const y = sy(value);
    svg.append(el("line", { x1: LEFT, x2: WIDTH - RIGHT, y1: y, y2: y, stroke: "#232b35" }));
    svg.append(el("text", { x: LEFT - 6, y: y + 4, "text-anchor": "end", fill: "#98a4b3", "font-size": 11, "font-family": "sans-serif" }, label(value)));
  }
  for (const value of xTicks) {
    const x = sx(value);
    svg.append(el("line", { x1: x, x2: x, y1: panel.y, y2: panel.y + panel.height, stroke: "#232b35" }));
  }
  svg.append(el("text", { x: 14, y: panel.y + panel.height / 2, fill: "#98a4b3", "font-size": 11, "font-family": "sans-serif",
    transform: `rotate(-90 14 ${panel.y + panel.height / 2})`, "text-anchor": "middle" }, panel.title));
  for (const series of panel.series) {
    svg.append(el("path", { d: seriesPath(distances, series.values, sx, sy), fill: "none", stroke: series.color, "stroke-width": 1.6,
      "data-series": series.name }));
  }
}

/** The chart of one sampled profile (an SVG element labelled for screen readers); moving
 * the pointer over it draws a cursor at the nearest sample and calls ``onCursor`` with
 * that sample's index (null when the pointer leaves). */
export function profileChart(result: ProfileResult, onCursor: (index: number | null) => void = () => {}): SVGSVGElement {
  const svg = el("svg", { xmlns: SVG_NS, viewBox: `0 0 ${WIDTH} ${HEIGHT}`, width: WIDTH, height: HEIGHT, role: "img", class: "profile-svg" });
  const f = result.figures;
  svg.append(el("title", {}, `Profile of ${result.samples.length} samples over ${label(f.length_m)} m: OHRC DEM (red) and reference (green) heights, difference below`));
  svg.append(el("rect", { x: 0, y: 0, width: WIDTH, height: HEIGHT, fill: "#12161c" }));
  const distances = result.samples.map((s) => s.distance_m);
  const span = extentOf(distances, 0);
  const sx = linearScale(span, [LEFT, WIDTH - RIGHT]);
  const xTicks = ticks(span[0], span[1], 8);
  drawPanel(svg, { ...TOP, title: "height (m)", series: [
    { name: "dem", values: result.samples.map((s) => s.dem_m), color: CHART_COLORS.dem },
    { name: "reference", values: result.samples.map((s) => s.reference_m), color: CHART_COLORS.reference },
  ] }, distances, sx, xTicks);
  drawPanel(svg, { ...BOTTOM, title: "DEM − ref (m)", series: [
    { name: "difference", values: result.samples.map((s) => s.difference_m), color: CHART_COLORS.difference },
  ] }, distances, sx, xTicks);
  for (const value of xTicks) {
    svg.append(el("text", { x: sx(value), y: BOTTOM.y + BOTTOM.height + 14, "text-anchor": "middle", fill: "#98a4b3", "font-size": 11, "font-family": "sans-serif" }, label(value)));
  }
  svg.append(el("text", { x: (LEFT + WIDTH) / 2, y: HEIGHT - 4, "text-anchor": "middle", fill: "#98a4b3", "font-size": 11, "font-family": "sans-serif" }, "distance along the line (m)"));
  const legend = [["OHRC DEM", CHART_COLORS.dem], ["NAC reference", CHART_COLORS.reference], ["difference", CHART_COLORS.difference]];
  legend.forEach(([name, color], i) => {
    const x = LEFT + 10 + i * 130;
    svg.append(el("line", { x1: x, x2: x + 18, y1: LEGEND_Y, y2: LEGEND_Y, stroke: color, "stroke-width": 3 }));
    svg.append(el("text", { x: x + 24, y: LEGEND_Y + 4, fill: "#e6ebf1", "font-size": 12, "font-family": "sans-serif" }, name));
  });
  addCursor(svg, distances, sx, onCursor);
  return svg;
}

/** The index of the sample nearest to ``distance`` (distances increasing). */
export function nearestSample(distances: number[], distance: number): number {
  let low = 0;
  let high = distances.length - 1;
  while (high - low > 1) {
    const middle = (low + high) >> 1;
    if (distances[middle] <= distance) low = middle;
    else high = middle;
  }
  return Math.abs(distances[high] - distance) < Math.abs(distance - distances[low]) ? high : low;
}

function addCursor(svg: SVGSVGElement, distances: number[], sx: (v: number) => number, onCursor: (index: number | null) => void): void {
  const line = el("line", { y1: TOP.y, y2: BOTTOM.y + BOTTOM.height, stroke: "#ffd400", "stroke-width": 1, visibility: "hidden", "data-cursor": "" });
  const area = el("rect", { x: LEFT, y: TOP.y, width: WIDTH - LEFT - RIGHT, height: BOTTOM.y + BOTTOM.height - TOP.y, fill: "transparent", "data-hover": "" });
  const span = extentOf(distances, 0);
  area.addEventListener("pointermove", (event) => {
    const box = svg.getBoundingClientRect();
    const x = ((event.clientX - box.left) / box.width) * WIDTH;
    const distance = span[0] + ((x - LEFT) / (WIDTH - LEFT - RIGHT)) * (span[1] - span[0]);
    const index = nearestSample(distances, distance);
    line.setAttribute("x1", String(sx(distances[index])));
    line.setAttribute("x2", String(sx(distances[index])));
    line.setAttribute("visibility", "visible");
    onCursor(index);
  });
  area.addEventListener("pointerleave", () => {
    line.setAttribute("visibility", "hidden");
    onCursor(null);
  });
  svg.append(line, area);
}

/** The chart drawn into a PNG (2x the SVG's size, for print). */
export async function chartPng(svg: SVGSVGElement, scale = 2): Promise<Blob> {
  const text = new XMLSerializer().serializeToString(svg);
  const url = URL.createObjectURL(new Blob([text], { type: "image/svg+xml" }));
  try {
    const image = new Image();
    image.src = url;
    await image.decode();
    const canvas = document.createElement("canvas");
    canvas.width = WIDTH * scale;
    canvas.height = HEIGHT * scale;
    const context = canvas.getContext("2d")!;
    context.scale(scale, scale);
    context.drawImage(image, 0, 0, WIDTH, HEIGHT);
    return await new Promise<Blob>((resolve, reject) =>
      canvas.toBlob((blob) => (blob ? resolve(blob) : reject(new Error("the browser could not encode the chart as PNG"))), "image/png"));
  } finally {
    URL.revokeObjectURL(url);
  }
}

/** Offer ``blob`` as a download named ``name``. */
export function download(blob: Blob, name: string): void {
  const url = URL.createObjectURL(blob);
  const link = document.createElement("a");
  link.href = url;
  link.download = name;
  document.body.append(link);
  link.click();
  link.remove();
  window.setTimeout(() => URL.revokeObjectURL(url), 10_000);
}
