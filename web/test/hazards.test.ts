// The hazard panel's pure parts: the landing ellipse's outline against its closed form
// (every point on (along/a)² + (across/b)² = 1, the major axis turned clockwise from
// north), the numbers typed into the form, and the chart's nearest sample.
import { describe, expect, it } from "vitest";
import { ellipseRing, parseNumbers } from "../src/review/hazards";
import { nearestSample } from "../src/review/chart";

describe("ellipseRing", () => {
  it("lies on the ellipse and turns its major axis clockwise from north", () => {
    const ring = ellipseRing([100, -50, 40, 25, 30]);
    const turn = (30 * Math.PI) / 180;
    for (const [x, y] of ring) {
      const dx = x - 100;
      const dy = y + 50;
      const along = dx * Math.sin(turn) + dy * Math.cos(turn);
      const across = dx * Math.cos(turn) - dy * Math.sin(turn);
      expect((along / 40) ** 2 + (across / 25) ** 2).toBeCloseTo(1, 10);
    }
    const [x0, y0] = ring[0]; // the major axis's end, 30 deg east of north
    expect(x0 - 100).toBeCloseTo(40 * Math.sin(turn), 10);
    expect(y0 + 50).toBeCloseTo(40 * Math.cos(turn), 10);
    expect(ring[ring.length - 1][0]).toBeCloseTo(x0, 10);
  });
});

describe("parseNumbers", () => {
  it("reads comma or space separated positive numbers and names the field otherwise", () => {
    expect(parseNumbers("2, 5", "baselines")).toEqual([2, 5]);
    expect(parseNumbers("40 25", "axes", 2)).toEqual([40, 25]);
    expect(() => parseNumbers("2, -1", "lander baselines")).toThrow(/lander baselines/);
    expect(() => parseNumbers("40", "ellipse semi-axes", 2)).toThrow(/2 positive numbers/);
  });
});

describe("nearestSample", () => {
  it("picks the sample nearest to a distance", () => {
    const distances = [0, 0.5, 1, 1.5, 2];
    expect(nearestSample(distances, -3)).toBe(0);
    expect(nearestSample(distances, 0.74)).toBe(1);
    expect(nearestSample(distances, 0.76)).toBe(2);
    expect(nearestSample(distances, 9)).toBe(4);
  });
});
