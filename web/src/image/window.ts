// Crop windows <x, y, width, height> in integer full-image pixels (x counts samples, y lines,
// from the image's top-left corner; CSM convention: the centre of the first pixel is
// (0.5, 0.5), so a window covers columns [x, x + width) and rows [y, y + height)).
// The image viewers draw image pixel (x, y) at map coordinate (x, -y): y down is negative
// map y. Everything here is pure and shared by the viewers, the fields and the tests.
import type { WindowTuple } from "../api/types";

export interface Window {
  x: number;
  y: number;
  width: number;
  height: number;
}

/** Image size in pixels: width = samples, height = lines. */
export interface ImageSize {
  width: number;
  height: number;
}

/** A drag handle of a window: which edges move (north = top, west = left), or all. */
export type Handle = "move" | "n" | "s" | "e" | "w" | "ne" | "nw" | "se" | "sw";

/** Smallest window the job accepts in each direction, pixels. */
export const MIN_WINDOW_PX = 16;

export const toTuple = (w: Window): WindowTuple => [w.x, w.y, w.width, w.height];
export const fromTuple = ([x, y, width, height]: readonly number[]): Window => ({ x, y, width, height });

export function sameWindow(a: Window | null, b: Window | null): boolean {
  if (a === null || b === null) return a === b;
  return a.x === b.x && a.y === b.y && a.width === b.width && a.height === b.height;
}

/** Map extent [minX, minY, maxX, maxY] of a window (image y down = negative map y). */
export function windowToExtent(w: Window): [number, number, number, number] {
  return [w.x, 0 - (w.y + w.height), w.x + w.width, 0 - w.y];
}

/** Image pixel coordinates (x right, y down) of a map coordinate, and back (0 - y: no -0). */
export const mapToImage = ([mx, my]: number[]): [number, number] => [mx, 0 - my];
export const imageToMap = ([x, y]: number[]): [number, number] => [x, 0 - y];

/** The window whose pixel edges are nearest to a map extent, clipped to the image
 * (null when nothing of it lies on the image). */
export function extentToWindow(extent: number[], size: ImageSize): Window | null {
  const x0 = Math.max(0, Math.round(extent[0]));
  const x1 = Math.min(size.width, Math.round(extent[2]));
  const y0 = Math.max(0, Math.round(-extent[3]));
  const y1 = Math.min(size.height, Math.round(-extent[1]));
  if (x1 <= x0 || y1 <= y0) return null;
  return { x: x0, y: y0, width: x1 - x0, height: y1 - y0 };
}

/** The same window moved and shrunk as little as possible to lie inside the image. */
export function clampWindow(w: Window, size: ImageSize): Window {
  const width = Math.max(1, Math.min(Math.round(w.width), size.width));
  const height = Math.max(1, Math.min(Math.round(w.height), size.height));
  const x = Math.min(Math.max(0, Math.round(w.x)), size.width - width);
  const y = Math.min(Math.max(0, Math.round(w.y)), size.height - height);
  return { x, y, width, height };
}

/** Why a window cannot be submitted (named ``label``), or null when it lies inside the image
 * with whole pixels and at least MIN_WINDOW_PX on each side. */
export function windowProblem(w: Window, size: ImageSize, label: string): string | null {
  const values = [w.x, w.y, w.width, w.height];
  if (!values.every(Number.isInteger)) return `${label}: x, y, width and height must be whole pixels`;
  if (w.x < 0 || w.y < 0) return `${label}: x and y must be at least 0`;
  if (w.width < MIN_WINDOW_PX || w.height < MIN_WINDOW_PX) {
    return `${label}: width and height must be at least ${MIN_WINDOW_PX} px`;
  }
  if (w.x + w.width > size.width) {
    return `${label}: x + width = ${w.x + w.width} exceeds the image width ${size.width}`;
  }
  if (w.y + w.height > size.height) {
    return `${label}: y + height = ${w.y + w.height} exceeds the image height ${size.height}`;
  }
  return null;
}

/** The window ``start`` after dragging ``handle`` by (dx, dy) image pixels: a move keeps the
 * size and stays inside the image; an edge follows the pointer to the nearest pixel edge, up
 * to the image border and no closer than MIN_WINDOW_PX to the opposite edge. */
export function dragWindow(start: Window, handle: Handle, dx: number, dy: number, size: ImageSize): Window {
  if (handle === "move") {
    return clampWindow({ ...start, x: start.x + dx, y: start.y + dy }, size);
  }
  let x0 = start.x;
  let y0 = start.y;
  let x1 = start.x + start.width;
  let y1 = start.y + start.height;
  const min = Math.min(MIN_WINDOW_PX, size.width, size.height);
  if (handle.includes("w")) x0 = Math.min(Math.max(0, Math.round(x0 + dx)), x1 - min);
  if (handle.includes("e")) x1 = Math.max(Math.min(size.width, Math.round(x1 + dx)), x0 + min);
  if (handle.includes("n")) y0 = Math.min(Math.max(0, Math.round(y0 + dy)), y1 - min);
  if (handle.includes("s")) y1 = Math.max(Math.min(size.height, Math.round(y1 + dy)), y0 + min);
  return { x: x0, y: y0, width: x1 - x0, height: y1 - y0 };
}

/** The handle of window ``w`` under image point (px, py) within ``tolerance`` pixels of an
 * edge (corners first), "move" inside it, null outside. */
export function handleAt(w: Window, px: number, py: number, tolerance: number): Handle | null {
  const x1 = w.x + w.width;
  const y1 = w.y + w.height;
  const inX = px >= w.x - tolerance && px <= x1 + tolerance;
  const inY = py >= w.y - tolerance && py <= y1 + tolerance;
  if (!inX || !inY) return null;
  const vertical = Math.abs(py - w.y) <= tolerance ? "n" : Math.abs(py - y1) <= tolerance ? "s" : "";
  const horizontal = Math.abs(px - w.x) <= tolerance ? "w" : Math.abs(px - x1) <= tolerance ? "e" : "";
  const edge = `${vertical}${horizontal}`;
  return edge ? (edge as Handle) : "move";
}

export interface WindowFields {
  x: string;
  y: string;
  width: string;
  height: string;
}

/** A window from the text of the four numeric fields, or the reason it is not one. */
export function parseWindowFields(fields: WindowFields): { window: Window } | { error: string } {
  const values: number[] = [];
  for (const name of ["x", "y", "width", "height"] as const) {
    const text = fields[name].trim();
    const value = Number(text);
    if (text === "" || !Number.isInteger(value)) return { error: `${name} must be a whole number of pixels` };
    values.push(value);
  }
  return { window: fromTuple(values) };
}

export function windowFieldText(w: Window): WindowFields {
  return { x: String(w.x), y: String(w.y), width: String(w.width), height: String(w.height) };
}

/** Parse "x,y,width,height" (the URL form); null when it is not four integers. */
export function parseWindowText(text: string | null): Window | null {
  if (!text) return null;
  const parts = text.split(",").map(Number);
  return parts.length === 4 && parts.every(Number.isInteger) ? fromTuple(parts) : null;
}

export const windowText = (w: Window): string => toTuple(w).join(",");

/** The map extent of an image: [0, -height, width, 0]. */
export const imageExtent = (size: ImageSize): [number, number, number, number] => [0, -size.height, size.width, 0];
