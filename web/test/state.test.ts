// URL state, API error messages, filters, colouring and the job form's checks.
import { describe, expect, it } from "vitest";
import { detailMessage, queryString } from "../src/api/client";
import { colorFootprints, rampColor } from "../src/catalog/coloring";
import { pairQuery } from "../src/catalog/filters";
import { shortId } from "../src/catalog/pairTable";
import { stageRange } from "../src/pair/jobForm";
import { defaultText, parameterValue, type ParameterSchema } from "../src/pair/parameterFields";
import { mergeQuery } from "../src/state/url";
import { bytes, duration } from "../src/ui/format";
import type { FootprintProperties } from "../src/api/types";

describe("URL state", () => {
  it("merges changes, drops emptied keys and sorts", () => {
    expect(mergeQuery("?b=2&a=1", { c: 3, a: null, b: "" })).toBe("?c=3");
    expect(mergeQuery("", { view: "25,-13,1.5", proj: "south" })).toBe("?proj=south&view=25%2C-13%2C1.5");
    expect(mergeQuery("?x=1", {})).toBe("?x=1");
  });

  it("builds the pairs query from the page URL with the API's own names", () => {
    const params = new URLSearchParams("b_over_h_min=0.55&b_over_h_max=&convergence_deg_max=40&status=all&bbox=20,-20,30,-10&view=1,2,3&junk=x");
    expect(pairQuery(params)).toEqual({ b_over_h_min: "0.55", convergence_deg_max: "40", status: "all", bbox: "20,-20,30,-10", sort: "-score" });
    expect(queryString({ a: 1, b: undefined, c: "", d: "x y" })).toBe("?a=1&d=x+y");
  });
});

describe("server messages", () => {
  it("reads FastAPI's string and validation details", () => {
    expect(detailMessage({ detail: "no pair 7 in the catalog" }, "x")).toBe("no pair 7 in the catalog");
    expect(detailMessage({ detail: [{ loc: ["body", "left_window"], msg: "outside the image" }] }, "x")).toBe("left_window: outside the image");
    expect(detailMessage("<html>", "502 Bad Gateway")).toBe("502 Bad Gateway");
  });
});

describe("footprint colouring", () => {
  const base: FootprintProperties = { id: "a", processing_level: "raw", start_utc: "2024-02-17T05:13:10Z", sun_elevation_deg: 10, sun_azimuth_deg: 0, pixel_resolution_m: 0.25, orbit_number: 1 };

  it("spans the ramp over the attribute's range and greys missing values", () => {
    const props = [base, { ...base, sun_elevation_deg: 30 }, { ...base, sun_elevation_deg: null }];
    const coloring = colorFootprints(props, "sun_elevation");
    expect(coloring.colors).toEqual([rampColor(0), rampColor(1), "#9e9e9e"]);
    expect(coloring.legend[0].text).toBe("10.0");
    expect(coloring.legend[4].text).toBe("30.0");
    expect(coloring.legend.at(-1)!.text).toBe("not in the label");
  });

  it("gives raw and calibrated products their own colours", () => {
    const coloring = colorFootprints([base, { ...base, processing_level: "calibrated" }], "processing_level");
    expect(new Set(coloring.colors).size).toBe(2);
    expect(coloring.legend.map((entry) => entry.text)).toEqual(["calibrated", "raw"]);
  });

  it("interpolates the ramp between its stops", () => {
    expect(rampColor(0)).toBe("rgb(68, 1, 84)");
    expect(rampColor(1)).toBe("rgb(253, 231, 37)");
    expect(rampColor(2)).toBe("rgb(253, 231, 37)");
  });
});

describe("job form checks and formatting", () => {
  it("writes stage ranges of the server's stage list as the API reads them", () => {
    const stages = ["crop", "match", "stereo", "grid", "validate"];
    expect(stageRange(stages, "crop", "validate")).toBeUndefined();
    expect(stageRange(stages, "crop", "grid")).toBe("crop..grid");
    expect(stageRange(stages, "stereo", "stereo")).toBe("stereo");
    expect(() => stageRange(stages, "grid", "crop")).toThrow(/comes after/);
    expect(() => stageRange(stages, "crop", "fill")).toThrow(/unknown stage fill: choose one of crop, match/);
  });

  it("reads parameter fields by their declarations", () => {
    const radius: ParameterSchema = { type: "integer", title: "ncc_radius", description: "", default: 4,
      minimum: 1, maximum: 15, "x-unit": "px", "x-advanced": true, "x-affects-output": true };
    expect(parameterValue("ncc_radius", radius, " 7 ")).toBe(7);
    expect(parameterValue("ncc_radius", radius, "")).toBeUndefined();
    expect(() => parameterValue("ncc_radius", radius, "2.5")).toThrow(/whole number/);
    expect(() => parameterValue("ncc_radius", radius, "0")).toThrow(/at least 1 px/);
    expect(() => parameterValue("ncc_radius", radius, "99")).toThrow(/at most 15 px/);
    const posting: ParameterSchema = { type: "number", title: "posting_m", description: "", default: null,
      minimum: 0.01, "x-unit": "m", "x-advanced": false, "x-affects-output": true, "x-derived": "the coarser GSD" };
    expect(parameterValue("posting_m", posting, "0.5")).toBe(0.5);
    expect(() => parameterValue("posting_m", posting, "NaN")).toThrow(/must be a number/);
    expect(defaultText(posting)).toBe("the coarser GSD");
    const repass: ParameterSchema = { type: "boolean", title: "align_repass", description: "", default: false,
      "x-advanced": true, "x-affects-output": true };
    expect(parameterValue("align_repass", repass, "false")).toBe(false);
    expect(parameterValue("align_repass", repass, "true")).toBe(true);
    const matcher: ParameterSchema = { type: "string", title: "matcher", description: "", default: "ncc",
      enum: ["ncc", "sgbm"], "x-advanced": false, "x-affects-output": true };
    expect(() => parameterValue("matcher", matcher, "census")).toThrow(/one of ncc, sgbm/);
    const transects: ParameterSchema = { type: ["object", "array"], title: "transects", description: "", default: null,
      "x-advanced": true, "x-affects-output": true };
    expect(parameterValue("transects", transects, '{"type": "LineString"}')).toEqual({ type: "LineString" });
    expect(() => parameterValue("transects", transects, "{")).toThrow(/not JSON/);
  });

  it("formats sizes, durations and product ids", () => {
    expect(bytes(3242001)).toBe("3.2 MB");
    expect(bytes(512)).toBe("512 B");
    expect(duration(75)).toBe("1 min 15 s");
    expect(shortId("ch2_ohr_nrp_20240217T0622266474_d_img_d18")).toBe("2024-02-17 06:22:26 nrp");
  });
});
