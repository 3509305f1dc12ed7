// Crop windows: pixel-edge snapping, clamping, the submit check, dragging and the syncing of
// the window model with its views.
import { describe, expect, it } from "vitest";
import {
  clampWindow,
  dragWindow,
  extentToWindow,
  handleAt,
  MIN_WINDOW_PX,
  parseWindowFields,
  parseWindowText,
  windowFieldText,
  windowProblem,
  windowText,
  windowToExtent,
  type Window,
} from "../src/image/window";
import { WindowModel, type WindowOrigin } from "../src/image/windowModel";

const SIZE = { width: 256, height: 320 };
const W: Window = { x: 10, y: 20, width: 100, height: 50 };

describe("window geometry", () => {
  it("maps a window to the map extent of its pixel edges and back", () => {
    expect(windowToExtent(W)).toEqual([10, -70, 110, -20]);
    expect(extentToWindow(windowToExtent(W), SIZE)).toEqual(W);
  });

  it("snaps a drawn extent to the nearest pixel edges and clips it to the image", () => {
    expect(extentToWindow([10.4, -70.6, 109.6, -19.5], SIZE)).toEqual({ x: 10, y: 20, width: 100, height: 51 });
    expect(extentToWindow([-50, -400, 100, 10], SIZE)).toEqual({ x: 0, y: 0, width: 100, height: 320 });
    expect(extentToWindow([300, -10, 400, 0], SIZE)).toBeNull();
  });

  it("moves and shrinks a window as little as possible to fit the image", () => {
    expect(clampWindow({ x: 200, y: -5, width: 100, height: 50 }, SIZE)).toEqual({ x: 156, y: 0, width: 100, height: 50 });
    expect(clampWindow({ x: 0, y: 0, width: 999, height: 999 }, SIZE)).toEqual({ x: 0, y: 0, width: 256, height: 320 });
  });

  it("refuses to submit a window outside the image, fractional or too small", () => {
    expect(windowProblem(W, SIZE, "left window")).toBeNull();
    expect(windowProblem({ ...W, x: 200 }, SIZE, "left window")).toBe("left window: x + width = 300 exceeds the image width 256");
    expect(windowProblem({ ...W, y: 300 }, SIZE, "w")).toBe("w: y + height = 350 exceeds the image height 320");
    expect(windowProblem({ ...W, x: -1 }, SIZE, "w")).toMatch(/at least 0/);
    expect(windowProblem({ ...W, width: 10.5 }, SIZE, "w")).toMatch(/whole pixels/);
    expect(windowProblem({ ...W, height: MIN_WINDOW_PX - 1 }, SIZE, "w")).toMatch(/at least 16 px/);
    expect(windowProblem({ x: 0, y: 0, width: 256, height: 320 }, SIZE, "w")).toBeNull();
  });
});

describe("dragging a window", () => {
  it("finds corners first, then edges, inside and outside", () => {
    expect(handleAt(W, 10, 20, 2)).toBe("nw");
    expect(handleAt(W, 110.5, 70, 2)).toBe("se");
    expect(handleAt(W, 60, 21, 2)).toBe("n");
    expect(handleAt(W, 109, 40, 2)).toBe("e");
    expect(handleAt(W, 60, 40, 2)).toBe("move");
    expect(handleAt(W, 200, 40, 2)).toBeNull();
  });

  it("moves by whole pixels and stays inside", () => {
    expect(dragWindow(W, "move", 5.4, -3.6, SIZE)).toEqual({ x: 15, y: 16, width: 100, height: 50 });
    expect(dragWindow(W, "move", 500, 500, SIZE)).toEqual({ x: 156, y: 270, width: 100, height: 50 });
  });

  it("resizes the grabbed edges only, up to the border and the minimum size", () => {
    expect(dragWindow(W, "se", 20.2, 9.7, SIZE)).toEqual({ x: 10, y: 20, width: 120, height: 60 });
    expect(dragWindow(W, "w", -30, 0, SIZE)).toEqual({ x: 0, y: 20, width: 110, height: 50 });
    expect(dragWindow(W, "n", 0, 100, SIZE)).toEqual({ x: 10, y: 54, width: 100, height: MIN_WINDOW_PX });
    expect(dragWindow(W, "e", 1000, 0, SIZE)).toEqual({ x: 10, y: 20, width: 246, height: 50 });
  });
});

describe("window fields and URL text", () => {
  it("round-trips the fields and the URL form", () => {
    expect(parseWindowFields(windowFieldText(W))).toEqual({ window: W });
    expect(parseWindowText(windowText(W))).toEqual(W);
  });

  it("names the field that is not a whole number", () => {
    expect(parseWindowFields({ x: "1", y: "", width: "3", height: "4" })).toEqual({ error: "y must be a whole number of pixels" });
    expect(parseWindowFields({ x: "1", y: "2", width: "3.5", height: "4" })).toEqual({ error: "width must be a whole number of pixels" });
    expect(parseWindowText("1,2,3")).toBeNull();
  });
});

describe("the window model shared by the views", () => {
  it("announces each real change once, with its origin, to every view", () => {
    const model = new WindowModel("left window", SIZE);
    const heard: [Window | null, WindowOrigin][] = [];
    model.onChange((window, origin) => heard.push([window, origin]));
    model.set(W, "map");
    model.set({ ...W }, "fields");
    model.set({ ...W, x: 11 }, "fields");
    model.set(null, "roi");
    expect(heard).toEqual([[W, "map"], [{ ...W, x: 11 }, "fields"], [null, "roi"]]);
  });

  it("keeps fields and map in sync both ways without echoing back", () => {
    const model = new WindowModel("right window", SIZE);
    const fields = { text: windowFieldText({ x: 0, y: 0, width: 0, height: 0 }), writes: 0 };
    const map = { window: null as Window | null, renders: 0 };
    model.onChange((window, origin) => {
      if (origin !== "fields" && window) {
        fields.text = windowFieldText(window);
        fields.writes += 1;
      }
    });
    model.onChange((window) => {
      map.window = window;
      map.renders += 1;
    });
    // The user drags on the map: the fields follow.
    model.set(dragWindow(W, "move", 4, 4, SIZE), "map");
    expect(fields.text).toEqual({ x: "14", y: "24", width: "100", height: "50" });
    // The user types: the map follows and the fields are not rewritten.
    const typed = parseWindowFields({ ...fields.text, width: "80" });
    if ("error" in typed) throw new Error(typed.error);
    model.set(typed.window, "fields");
    expect(map.window).toEqual({ x: 14, y: 24, width: 80, height: 50 });
    expect([fields.writes, map.renders]).toEqual([1, 2]);
  });

  it("says why its window cannot be submitted", () => {
    const model = new WindowModel("left window", SIZE);
    expect(model.problem()).toMatch(/draw it on the image/);
    model.set({ x: 250, y: 0, width: 20, height: 20 }, "fields");
    expect(model.problem()).toBe("left window: x + width = 270 exceeds the image width 256");
  });
});
