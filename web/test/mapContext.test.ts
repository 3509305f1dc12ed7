// Map context of the catalog and pair pages: graticule labels, places and regions in words,
// the share of a pair a DTM covers, the drape of a product image on its footprint quad, the
// job results' figures with units, and the user basemap's tile addresses.
import { describe, expect, it } from "vitest";
import { basemapTileUrl } from "../src/catalog/basemapLayer";
import { bilinear, inverseBilinear, inverseLattice, latticePoint, registered, type Lattice } from "../src/catalog/imageryLayer";
import { figureName, figureUnit, figureValue, finalDem, headlineFigures } from "../src/jobs/results";
import { coveringDtm } from "../src/pair/jobForm";
import { formatLatitude, formatLongitude, GRATICULE_INTERVALS } from "../src/geo/projections";
import { coveredFraction, describeBox, parseLonLat, ringBox } from "../src/geo/region";
import type { Artifact, JobStage, ReferenceDtm } from "../src/api/types";

describe("graticule labels", () => {
  it("are distinct for neighbouring lines at every spacing", () => {
    for (const interval of GRATICULE_INTERVALS) {
      const count = Math.min(40, Math.floor(360 / interval));  // once round the Moon at most
      const lines = Array.from({ length: count }, (_, k) => 24.5 + k * interval);
      expect(new Set(lines.map((lon) => formatLongitude(lon))).size, `spacing ${interval}`).toBe(count);
      const lats = Array.from({ length: 40 }, (_, k) => -13 + k * Math.min(interval, 1));
      expect(new Set(lats.map((lat) => formatLatitude(lat))).size, `spacing ${interval}`).toBe(40);
    }
    expect(formatLongitude(-10)).toBe("350° E");
    expect(formatLongitude(359.99999)).toBe("0° E");
    expect(formatLatitude(-13.05)).toBe("13.05° S");
  });
});

describe("places and regions", () => {
  it("reads lon, lat in the usual forms and says a box in words", () => {
    expect(parseLonLat("32.1, -69.4")).toEqual([32.1, -69.4]);
    expect(parseLonLat("-10 5")).toEqual([350, 5]);
    expect(parseLonLat("32")).toBeNull();
    expect(parseLonLat("10, 95")).toBeNull();
    expect(describeBox({ lonMin: 24.9, latMin: -13.1, lonMax: 25.1, latMax: -12.9 })).toBe("24.9° E to 25.1° E, 13.1° S to 12.9° S");
    expect(describeBox({ lonMin: 359, latMin: 0, lonMax: 1, latMax: 2 })).toBe("359° E to 1° E (across 0/360), 0° to 2° N");
  });

  it("measures the share of a box inside another, across the seam too", () => {
    const pair = ringBox([[24.9, -13.1], [25.1, -13.1], [25.1, -12.9], [24.9, -12.9], [24.9, -13.1]]);
    expect(coveredFraction(pair, { lonMin: 20, lonMax: 30, latMin: -20, latMax: 0 })).toBeCloseTo(1, 12);
    expect(coveredFraction(pair, { lonMin: 25, lonMax: 30, latMin: -13, latMax: 0 })).toBeCloseTo(0.25, 12);
    expect(coveredFraction(pair, { lonMin: 26, lonMax: 30, latMin: -20, latMax: 0 })).toBe(0);
    const seam = { lonMin: 359.5, lonMax: 0.5, latMin: 0, latMax: 1 };
    expect(coveredFraction(seam, { lonMin: 0, lonMax: 10, latMin: 0, latMax: 1 })).toBeCloseTo(0.5, 12);
    expect(coveredFraction(seam, { lonMin: 350, lonMax: 359.75, latMin: 0, latMax: 1 })).toBeCloseTo(0.25, 12);
  });

  it("chooses the DTM covering most of the pair, the finer on a tie", () => {
    const dtm = (id: number, box: [number, number, number, number], resolution: number) =>
      ({ id, lon_min: box[0], lat_min: box[1], lon_max: box[2], lat_max: box[3], resolution_x: resolution, nodata_fraction: 0 }) as ReferenceDtm;
    const pair = { lonMin: 25, lonMax: 26, latMin: -13, latMax: -12 };
    const chosen = coveringDtm([dtm(1, [25.5, -13, 27, -12], 1), dtm(2, [24, -14, 27, -11], 5), dtm(3, [24, -14, 27, -11], 2), dtm(4, [100, 0, 101, 1], 1)], pair);
    expect(chosen?.dtm.id).toBe(3);
    expect(coveringDtm([dtm(4, [100, 0, 101, 1], 1)], pair)).toBeNull();
  });
});

describe("the product imagery drape", () => {
  it("maps image fractions onto the footprint quad and back", () => {
    const quad: [number, number][] = [[0, 100], [80, 110], [90, 0], [-5, 10]];  // a skewed, rotated footprint
    expect(bilinear(quad, 0, 0)).toEqual([0, 100]);
    expect(bilinear(quad, 1, 1)).toEqual([90, 0]);
    for (const [u, v] of [[0.1, 0.2], [0.5, 0.5], [0.9, 0.7], [1.2, -0.1]]) {
      const [x, y] = bilinear(quad, u, v);
      const [uu, vv] = inverseBilinear(quad, x, y);
      expect(uu).toBeCloseTo(u, 9);
      expect(vv).toBeCloseTo(v, 9);
    }
  });
});

describe("the camera lattice drape", () => {
  // A 5 x 5 lattice of a strip that bends (its attitude drifting): x = 100 u + 8 v^2,
  // y = 400 v, so the four corners' bilinear map misses its middle by up to 2 units.
  const size = 5;
  const bent = (u: number, v: number): [number, number] => [100 * u + 8 * v * v, 400 * v];
  const points = new Float64Array(2 * size * size);
  for (let r = 0; r < size; r += 1) for (let c = 0; c < size; c += 1) points.set(bent(c / 4, r / 4), 2 * (r * size + c));
  const lattice: Lattice = { size, points };

  it("passes through every lattice point and inverts to 1e-9 inside the cells", () => {
    for (let r = 0; r < size; r += 1) for (let c = 0; c < size; c += 1) expect(latticePoint(lattice, c / 4, r / 4)).toEqual(bent(c / 4, r / 4));
    for (const [u, v] of [[0.1, 0.2], [0.5, 0.5], [0.93, 0.71], [0.25, 0.999]]) {
      const [x, y] = latticePoint(lattice, u, v);
      const [uu, vv] = inverseLattice(lattice, x, y);
      expect(uu).toBeCloseTo(u, 9);
      expect(vv).toBeCloseTo(v, 9);
    }
    const corners: [number, number][] = [bent(0, 0), bent(1, 0), bent(1, 1), bent(0, 1)];
    const [x] = latticePoint(lattice, 0, 0.5);
    expect(x - bilinear(corners, 0, 0.5)[0]).toBeCloseTo(-2, 9);  // the bend the corners miss
  });

  it("is moved onto the footprint by the corner quads' difference, keeping its bend", () => {
    const footprint: [number, number][] = [[1000, 0], [1100, 0], [1108, 400], [1008, 400]];  // 1000 east
    const moved = registered(lattice, footprint);
    expect(latticePoint(moved, 0, 0)).toEqual([1000, 0]);
    expect(latticePoint(moved, 1, 1)).toEqual([1108, 400]);
    const [x, y] = latticePoint(moved, 0.3, 0.5);
    const [bx, by] = bent(0.3, 0.5);
    expect(x - bx).toBeCloseTo(1000, 9);
    expect(y - by).toBeCloseTo(0, 9);
  });
});

describe("job results", () => {
  it("name the final DEM and give figures their units", () => {
    const artifact = (path: string) => ({ path, size: 1, url: `/x/${path}`, modified: "" }) as Artifact;
    expect(finalDem([artifact("60-grid/dem.tif"), artifact("80-fill/dem.tif"), artifact("70-align/dem.tif")])?.path).toBe("80-fill/dem.tif");
    expect(finalDem([artifact("60-grid/ortho.tif")])).toBeNull();
    expect(figureUnit("posting_m")).toBe("m");
    expect(figureName("height_min_m")).toBe("height min");
    expect(figureUnit("valid_fraction")).toBe("%");
    expect(figureUnit("convergence_deg")).toBe("°");
    expect(figureUnit("size")).toBe("");
    expect(figureValue("valid_fraction", 0.5)).toBe("50.0");
    expect(figureValue("coarse_shift_m", [1.25, -3])).toBe("1.250, -3");
    expect(figureValue("crs", "+proj=stere")).toBeNull();
    const stage = { name: "align", figures: { coarse_confidence: 0.9, residual_after: { rmse: 1.5, note: "x" }, crs: "PROJ", steps: { a: 1 } } } as unknown as JobStage;
    expect(headlineFigures([stage])).toEqual([
      { stage: "align", key: "coarse_confidence", name: "coarse confidence", value: "0.9000", unit: "" },
      { stage: "align", key: "residual_after.rmse", name: "residual after rmse", value: "1.500", unit: "m" },
    ]);
  });
});

describe("user basemap tile addresses", () => {
  const base = { name: "trek", max_zoom: 20, tile_size: 256 };
  const wmts = { ...base, kind: "wmts" as const, lon_origin: -180, url: "https://t/{TileMatrix}/{TileRow}/{TileCol}.jpg" };

  it("count a WMTS basemap's columns from 180 W", () => {
    // zoom 1: 4 x 2 tiles of 90 degrees; the app's first column (0..90 E) is WMTS column 2
    expect(basemapTileUrl(wmts, 1, 0, 1)).toBe("https://t/1/1/2.jpg");
    expect(basemapTileUrl(wmts, 1, 3, 0)).toBe("https://t/1/0/1.jpg");  // 270..360 E: 90 W..0
    expect(basemapTileUrl(wmts, 0, 1, 0)).toBe("https://t/0/0/0.jpg");  // 180..360 E: 180 W..0
  });

  it("fill a WMTS GetTile query (KVP)", () => {
    const kvp = { ...wmts, url: "https://t/wmts?SERVICE=WMTS&REQUEST=GetTile&TILEMATRIX={TileMatrix}&TILEROW={TileRow}&TILECOL={TileCol}" };
    expect(basemapTileUrl(kvp, 3, 1, 2)).toBe("https://t/wmts?SERVICE=WMTS&REQUEST=GetTile&TILEMATRIX=3&TILEROW=2&TILECOL=9");
  });

  it("address XYZ and GeoTIFF basemaps in the app's own grid", () => {
    const xyz = { ...base, kind: "xyz" as const, lon_origin: 0, url: "https://t/{z}/{x}/{y}.png" };
    expect(basemapTileUrl(xyz, 3, 5, 2)).toBe("https://t/3/5/2.png");
  });
});
