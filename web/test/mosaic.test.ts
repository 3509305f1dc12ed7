// Pure logic of the mosaic builder: the DEMs offered, the priority order as DEMs are ticked,
// unticked and moved, the form's checks naming each field, the request body, the links.
import { describe, expect, it } from "vitest";
import type { Dem } from "../src/review/api";
import * as model from "../src/mosaic/model";
import type { MosaicFields } from "../src/mosaic/model";

const { BLEND_PX_DEFAULT, defaultName, jobLink, move, mosaicRequest, problems, reviewLink, splitDems, toggle } = model;

const dem = (id: string, kind: Dem["kind"]): Dem => ({
  id, kind, label: id, job_id: null, stage: null, width: 10, height: 10, posting_m: 1, reference: null, modified: "",
});

const fields = (changes: Partial<MosaicFields> = {}): MosaicFields => ({
  name: "rim", order: ["job:a:fill", "mosaic:b"], reference: "", blendPx: String(BLEND_PX_DEFAULT), posting: "", ...changes,
});

describe("DEMs offered", () => {
  it("blends job DEMs and mosaics and lays reference DTMs beneath", () => {
    const { blendable, dtms } = splitDems([dem("job:a:fill", "job"), dem("dtm:1", "dtm"), dem("mosaic:b", "mosaic")]);
    expect(blendable.map((d) => d.id)).toEqual(["job:a:fill", "mosaic:b"]);
    expect(dtms.map((d) => d.id)).toEqual(["dtm:1"]);
  });
});

describe("priority order", () => {
  it("puts a ticked DEM last and drops an unticked one", () => {
    let order = toggle([], "a", true);
    order = toggle(order, "b", true);
    order = toggle(order, "c", true);
    expect(order).toEqual(["a", "b", "c"]);
    expect(toggle(order, "b", false)).toEqual(["a", "c"]);
    expect(toggle(order, "a", true)).toEqual(["b", "c", "a"]);
    expect(toggle(order, "x", false)).toEqual(order);
  });

  it("moves a DEM up and down, never past the ends", () => {
    const order = ["a", "b", "c"];
    expect(move(order, "c", -1)).toEqual(["a", "c", "b"]);
    expect(move(order, "a", 1)).toEqual(["b", "a", "c"]);
    expect(move(order, "a", -1)).toEqual(order);
    expect(move(order, "c", 1)).toEqual(order);
    expect(move(order, "c", -5)).toEqual(["c", "a", "b"]);
    expect(move(order, "x", -1)).toEqual(order);
    expect(order).toEqual(["a", "b", "c"]);
  });
});

describe("form checks", () => {
  it("finds no problem in a good form", () => {
    expect(problems(fields())).toEqual([]);
    expect(problems(fields({ posting: "0.5", name: "north_rim-2.v1" }))).toEqual([]);
  });

  it("names the field of each problem", () => {
    const fieldsOf = (changes: Partial<MosaicFields>) => problems(fields(changes)).map((p) => p.field);
    expect(fieldsOf({ order: [] })).toEqual(["dems"]);
    expect(fieldsOf({ name: "" })).toEqual(["name"]);
    expect(fieldsOf({ name: "two words" })).toEqual(["name"]);
    expect(fieldsOf({ name: "../up" })).toEqual(["name"]);
    expect(fieldsOf({ name: "x".repeat(101) })).toEqual(["name"]);
    expect(fieldsOf({ blendPx: "0" })).toEqual(["blend_px"]);
    expect(fieldsOf({ blendPx: "2.5" })).toEqual(["blend_px"]);
    expect(fieldsOf({ blendPx: "" })).toEqual(["blend_px"]);
    expect(fieldsOf({ posting: "-1" })).toEqual(["posting_m"]);
    expect(fieldsOf({ posting: "abc" })).toEqual(["posting_m"]);
    expect(fieldsOf({ order: [], name: "", blendPx: "-3" })).toEqual(["name", "dems", "blend_px"]);
  });
});

describe("request", () => {
  it("keeps the priority order and leaves out empty optional fields", () => {
    expect(mosaicRequest(fields({ name: " rim " }))).toEqual({ name: "rim", dems: ["job:a:fill", "mosaic:b"], blend_px: 14 });
  });

  it("carries the reference DTM, blending length and posting", () => {
    expect(mosaicRequest(fields({ reference: "dtm:3", blendPx: "20", posting: "0.25" }))).toEqual({
      name: "rim", dems: ["job:a:fill", "mosaic:b"], reference_dtm: "dtm:3", blend_px: 20, posting_m: 0.25,
    });
  });

  it("refuses a form with problems, saying them all", () => {
    expect(() => mosaicRequest(fields({ order: [], blendPx: "0" }))).toThrow(/tick one DEM.*blending length/);
  });
});

describe("names and links", () => {
  it("names a new mosaic after the time", () => {
    expect(defaultName(new Date(Date.UTC(2026, 11, 20, 9, 5)))).toBe("mosaic-20261220-0905");
    expect(problems(fields({ name: defaultName(new Date()) }))).toEqual([]);
  });

  it("links to the job and to the review of its mosaic DEM", () => {
    expect(jobLink("abc")).toBe("jobs.html?id=abc");
    expect(reviewLink("abc")).toBe("review.html?dem=job%3Aabc%3Amosaic");
  });
});
