// The flat footprint geometry of the catalog's canvas layer and its picking.
import { describe, expect, it } from "vitest";
import { footprintGeometry, ringContains } from "../src/catalog/footprintLayer";

describe("the footprint layer's geometry", () => {
  it("keeps rings flat with their starts and boxes, and picks points inside them", () => {
    const square = [0, 0, 10, 0, 10, 10, 0, 10, 0, 0];
    const triangle = [20, 0, 30, 0, 20, 10, 20, 0];
    const geometry = footprintGeometry([square, triangle]);
    expect([...geometry.starts]).toEqual([0, 10, 18]);
    expect([...geometry.boxes]).toEqual([0, 0, 10, 10, 20, 0, 30, 10]);
    expect(ringContains(geometry, 0, 5, 5)).toBe(true);
    expect(ringContains(geometry, 0, 15, 5)).toBe(false);
    expect(ringContains(geometry, 1, 22, 2)).toBe(true);
    // Above the hypotenuse x + y = 30 of the triangle.
    expect(ringContains(geometry, 1, 28, 5)).toBe(false);
  });
});
