// Lunar projections against closed forms and round trips.
import { getTransform } from "ol/proj";
import { describe, expect, it } from "vitest";
import {
  chooseProjection,
  converter,
  fromMap,
  lon360,
  MOON_RADIUS_M,
  olProjection,
  polarRadius,
  ringToMap,
  toMap,
  type MapProjectionName,
} from "../src/geo/projections";
import { boxOfMapExtent, formatBox, longitudeArc, parseBox } from "../src/geo/region";

const DEG = Math.PI / 180;

describe("equirectangular 0..360 east", () => {
  it("puts 180 E at x = 0 and 0 E / 360 E at the map edges, x = R * (lon - 180) * pi / 180", () => {
    expect(toMap("equirectangular", 180, 0)[0]).toBeCloseTo(0, 6);
    const [x, y] = toMap("equirectangular", 230, 4);
    expect(x).toBeCloseTo(MOON_RADIUS_M * 50 * DEG, 3);
    expect(y).toBeCloseTo(MOON_RADIUS_M * 4 * DEG, 3);
    expect(toMap("equirectangular", 0.001, 0)[0]).toBeCloseTo(-Math.PI * MOON_RADIUS_M + MOON_RADIUS_M * 0.001 * DEG, 2);
  });

  it("returns longitudes 0..360 east on the way back", () => {
    const [lon, lat] = fromMap("equirectangular", ...toMap("equirectangular", 350.25, -12.5));
    expect(lon).toBeCloseTo(350.25, 9);
    expect(lat).toBeCloseTo(-12.5, 9);
  });

  it("keeps a footprint across the 0/360 seam in one piece", () => {
    const flat = ringToMap("equirectangular", [[359.9, 1], [360.1, 1], [360.1, 2], [359.9, 2], [359.9, 1]]);
    const xs = flat.filter((_, i) => i % 2 === 0);
    expect(flat[1]).toBeCloseTo(MOON_RADIUS_M * DEG, 3);
    expect(Math.max(...xs) - Math.min(...xs)).toBeCloseTo(MOON_RADIUS_M * 0.2 * DEG, 3);
  });
});

describe("polar stereographic (IAU_2015:30135 / 30130)", () => {
  it("maps the poles to the origin and a parallel to rho = 2 R tan((90 - |lat|) / 2)", () => {
    const [x0, y0] = toMap("south", 12, -90);
    expect(Math.hypot(x0, y0)).toBeLessThan(1e-6);
    const [x, y] = toMap("south", 32, -69);
    expect(Math.hypot(x, y)).toBeCloseTo(2 * MOON_RADIUS_M * Math.tan(10.5 * DEG), 3);
    expect(polarRadius(-69)).toBeCloseTo(Math.hypot(x, y), 6);
    // South polar: x = rho sin(lon), y = rho cos(lon) (the 0 E meridian points up the map).
    expect(x).toBeCloseTo(polarRadius(-69) * Math.sin(32 * DEG), 3);
    expect(y).toBeCloseTo(polarRadius(-69) * Math.cos(32 * DEG), 3);
    const [xn, yn] = toMap("north", 90, 80);
    expect(xn).toBeCloseTo(polarRadius(80), 3);
    expect(yn).toBeCloseTo(0, 3);
  });

  it.each<[MapProjectionName, number, number]>([
    ["south", 32, -69],
    ["south", 342.5, -85.25],
    ["north", 123.4, 71.2],
    ["equirectangular", 25, -13],
  ])("round-trips %s (%f E, %f)", (name, lon, lat) => {
    const [backLon, backLat] = fromMap(name, ...toMap(name, lon, lat));
    expect(backLon).toBeCloseTo(lon, 8);
    expect(backLat).toBeCloseTo(lat, 8);
  });

  it("agrees with proj4's forward projection to a micrometre", () => {
    for (const name of ["equirectangular", "south", "north"] as const) {
      for (let lon = 0; lon < 360; lon += 17.3) {
        for (const lat of name === "south" ? [-89.9, -75, -60.5, -46] : name === "north" ? [46, 60.5, 75, 89.9] : [-80, -13, 0, 4, 45]) {
          const [x, y] = toMap(name, lon, lat);
          const [px, py] = converter(name).forward([lon, lat]);
          expect(Math.abs(x - px) + Math.abs(y - py)).toBeLessThan(1e-6);
        }
      }
    }
  });

  it("is what OpenLayers uses for degrees (the graticule's EPSG:4326 input, no datum shift)", () => {
    const transform = getTransform("EPSG:4326", olProjection("south"))!;
    const [x, y] = transform([32, -69]);
    const [ex, ey] = toMap("south", 32, -69);
    expect(x).toBeCloseTo(ex, 3);
    expect(y).toBeCloseTo(ey, 3);
  });
});

describe("choosing a projection and drawing regions", () => {
  it("chooses a polar projection only when every footprint is beyond 60 degrees", () => {
    expect(chooseProjection([-69, -85])).toBe("south");
    expect(chooseProjection([70, 88])).toBe("north");
    expect(chooseProjection([-69, -13])).toBe("equirectangular");
    expect(chooseProjection([])).toBe("equirectangular");
  });

  it("wraps longitudes into 0..360", () => {
    expect(lon360(-10)).toBe(350);
    expect(lon360(370)).toBe(10);
    expect(lon360(0)).toBe(0);
  });

  it("finds the shortest arc of longitudes, across the seam when shorter", () => {
    expect(longitudeArc([10, 20, 15])).toEqual([10, 20]);
    expect(longitudeArc([355, 5, 359])).toEqual([355, 5]);
  });

  it("turns a drawn equirectangular rectangle back into its lon/lat box", () => {
    const [x0, y0] = toMap("equirectangular", 20, -20);
    const [x1, y1] = toMap("equirectangular", 30, -10);
    const box = boxOfMapExtent("equirectangular", [x0, y0, x1, y1]);
    expect(box.lonMin).toBeCloseTo(20, 6);
    expect(box.lonMax).toBeCloseTo(30, 6);
    expect(box.latMin).toBeCloseTo(-20, 6);
    expect(box.latMax).toBeCloseTo(-10, 6);
    expect(formatBox(box)).toBe("20,-20,30,-10");
    expect(parseBox(formatBox(box))).toEqual({ lonMin: 20, latMin: -20, lonMax: 30, latMax: -10 });
  });

  it("covers every longitude for a polar rectangle around the pole", () => {
    const half = polarRadius(-80);
    const box = boxOfMapExtent("south", [-half, -half, half, half]);
    expect(box).toMatchObject({ lonMin: 0, lonMax: 360, latMin: -90 });
    // The rectangle's corners lie further from the pole than its edge midpoints.
    expect(box.latMax).toBeCloseTo(-90 + 2 * Math.atan(Math.SQRT2 * Math.tan(5 * DEG)) / DEG, 6);
  });

  it("rejects malformed boxes", () => {
    expect(parseBox("1,2,3")).toBeNull();
    expect(parseBox("10,-5,400,5")).toBeNull();
    expect(parseBox("10,5,20,-5")).toBeNull();
  });
});
