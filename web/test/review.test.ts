// Pure logic of the review page: chart scales and ticks, series paths with gaps, the swipe
// clip, the DEM choice, typed profile lines, validation rows, and the DEM's own projection.
import { getTransform } from "ol/proj";
import { describe, expect, it } from "vitest";
import { LUNAR_GEOGRAPHIC, MOON_RADIUS_M } from "../src/geo/projections";
import type { Dem, DemTiles } from "../src/review/api";
import { chooseDem, formatLine, parseLine, validationRows } from "../src/review/choose";
import { demProjection, demTileUrl, hashText } from "../src/review/maps";
import { extentOf, linearScale, niceStep, seriesPath, ticks } from "../src/review/scale";
import { clampFraction, divideX, swipeClip } from "../src/review/swipe";

describe("chart scales", () => {
  it("maps domain ends onto range ends, screen y running backwards", () => {
    const sy = linearScale([-2, 6], [200, 10]);
    expect(sy(-2)).toBe(200);
    expect(sy(6)).toBe(10);
    expect(sy(2)).toBeCloseTo(105, 10);
    expect(linearScale([3, 3], [0, 100])(3)).toBe(50);
  });

  it("picks 1, 2, 5 x 10^n steps and ticks inside the extent", () => {
    expect(niceStep(10, 5)).toBe(2);
    expect(niceStep(0.87, 4)).toBe(0.2);
    expect(niceStep(730, 8)).toBe(100);
    expect(ticks(-0.83, 0.83, 4)).toEqual([-0.5, 0, 0.5]);
    expect(ticks(-0.83, 0.83, 8)).toEqual([-0.8, -0.6, -0.4, -0.2, 0, 0.2, 0.4, 0.6, 0.8]);
    expect(ticks(0, 87.29, 8)).toEqual([0, 10, 20, 30, 40, 50, 60, 70, 80]);
  });

  it("pads the finite extent and ignores nulls", () => {
    expect(extentOf([1, null, 3, Number.NaN], 0.25)).toEqual([0.5, 3.5]);
    expect(extentOf([2, 2])).toEqual([1.5, 2.5]);
    expect(extentOf([null])).toEqual([0, 1]);
  });

  it("breaks a series at no-data samples", () => {
    const identity = (v: number) => v;
    expect(seriesPath([0, 1, 2, 3, 4], [5, 6, null, 7, 8], identity, identity)).toBe("M0 5 L1 6 M3 7 L4 8");
    expect(seriesPath([0, 1], [null, null], identity, identity)).toBe("");
  });
});

describe("swipe clip", () => {
  it("keeps the part right of the divide", () => {
    expect(swipeClip(0.25, 800, 400)).toEqual([[200, 0], [800, 0], [800, 400], [200, 400]]);
    expect(swipeClip(1.7, 800, 400)[0]).toEqual([800, 0]);
    expect(swipeClip(-1, 800, 400)[0]).toEqual([0, 0]);
    expect(clampFraction(Number.NaN)).toBe(0.5);
    expect(divideX(0.5, 640)).toBe(320);
  });
});

const dem = (id: string, kind: Dem["kind"], job: string | null, stage: string | null): Dem => ({
  id, kind, label: id, job_id: job, stage, width: 10, height: 10, posting_m: 1, reference: null, modified: "",
});

describe("DEM choice", () => {
  const dems = [dem("job:a:grid", "job", "a", "grid"), dem("job:a:fill", "job", "a", "fill"),
    dem("job:b:grid", "job", "b", "grid"), dem("dtm:1", "dtm", null, null)];

  it("takes the id asked for, else the job's most finished DEM, else the first job DEM", () => {
    expect(chooseDem(dems, "dtm:1", null)?.id).toBe("dtm:1");
    expect(chooseDem(dems, null, "a")?.id).toBe("job:a:fill");
    expect(chooseDem(dems, "gone", "b")?.id).toBe("job:b:grid");
    expect(chooseDem(dems, null, null)?.id).toBe("job:a:grid");
    expect(chooseDem([dems[3]], null, null)?.id).toBe("dtm:1");
    expect(chooseDem([], null, null)).toBeNull();
  });
});

describe("typed profile lines", () => {
  it("reads 'x y; x y' and writes it back", () => {
    expect(parseLine("-20 0; 20,5 ;")).toEqual([[-20, 0], [20, 5]]);
    expect(parseLine(formatLine([[1.234, -5], [7, 8.5]]))).toEqual([[1.23, -5], [7, 8.5]]);
  });

  it("names the bad vertex", () => {
    expect(() => parseLine("1 2; 3 x")).toThrow(/vertex 2 \("3 x"\)/);
    expect(() => parseLine("1 2")).toThrow(/two vertices/);
  });
});

describe("validation rows", () => {
  it("picks the native figures, the void fraction and the offset; missing ones null", () => {
    const rows = validationRows({ native: { rmse: 0.39, nmad: 0.42, bias: -0.02 }, void_fraction: 0.007,
      horizontal_offset: { east_m: -0.2, north_m: 0.12, magnitude_m: 0.233 } });
    const byKey = Object.fromEntries(rows.map((row) => [row.key, row.value]));
    expect(byKey).toEqual({ rmse: 0.39, nmad: 0.42, bias: -0.02, le90: null, void_fraction: 0.007,
      offset_east: -0.2, offset_north: 0.12, offset: 0.233 });
  });
});

describe("the DEM's projection", () => {
  const tiles: DemTiles = {
    crs: `+proj=stere +lat_0=-13 +lon_0=25 +k=1 +x_0=0 +y_0=0 +R=${MOON_RADIUS_M} +units=m +no_defs +type=crs`, crs_wkt: "",
    extent: [-32, -31, 33, 31], origin: [-32, 31], tile_size: 256, max_zoom: 0, resolutions: [0.29],
    url: "/api/dems/job:x:grid/tiles/{z}/{x}/{y}.png", styles: [], layers: [],
  };

  it("is registered with OpenLayers: the centre is (lon_0, lat_0), and 100 m north is 2 atan(50 / R) further", () => {
    const projection = demProjection(tiles);
    expect(projection.getCode()).toBe(`OHRC:${hashText(tiles.crs)}`);
    expect(projection.getExtent()).toEqual(tiles.extent);
    const toLonLat = getTransform(projection, LUNAR_GEOGRAPHIC)!;
    const [lon, lat] = toLonLat([0, 0]);
    expect(lon).toBeCloseTo(25, 9);
    expect(lat).toBeCloseTo(-13, 9);
    // Stereographic on the sphere (k = 1) along the central meridian: rho = 2 R tan(c / 2).
    const north = toLonLat([0, 100]);
    expect(north[1] + 13).toBeCloseTo((2 * Math.atan(50 / MOON_RADIUS_M) * 180) / Math.PI, 9);
    expect(demProjection(tiles)).toBe(projection);
  });

  it("fills the tile template and sends the sun only to the hillshade", () => {
    expect(demTileUrl(tiles, 0, 1, 2, "reference", { style: "hillshade", azimuth: 90, elevation: 30 }))
      .toBe("/api/dems/job:x:grid/tiles/0/1/2.png?style=hillshade&azimuth=90&elevation=30&layer=reference");
    expect(demTileUrl(tiles, 0, 0, 0, "dem", { style: "slope", azimuth: 90, elevation: 30 }))
      .toBe("/api/dems/job:x:grid/tiles/0/0/0.png?style=slope&layer=dem");
  });
});
