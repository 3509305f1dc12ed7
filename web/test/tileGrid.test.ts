// The jobs page's tile grid in words: the counts of a stage's tiles by state.
import { describe, expect, it } from "vitest";
import { tileCounts, type TiledStage } from "../src/jobs/tileGrid";

function stage(states: TiledStage["tiles"][number]["state"][]): TiledStage {
  return {
    stage: "stereo", state: "running",
    tiles: states.map((state, i) => ({ id: `r0c${i}`, window: [128 * i, 0, 128, 128], state })),
  };
}

describe("tileCounts", () => {
  it("counts the done tiles of all and names the running and failed ones", () => {
    expect(tileCounts(stage(["done", "done", "running", "pending", "failed", "pending"])))
      .toBe("2 of 6 done, 1 running, 1 failed twice");
  });
  it("leaves out the states no tile is in", () => {
    expect(tileCounts(stage(["done", "done"]))).toBe("2 of 2 done");
    expect(tileCounts(stage(["pending"]))).toBe("0 of 1 done");
  });
});
