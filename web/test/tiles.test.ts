// The image pyramid's tile maths against the server's contract, and OpenLayers' tile grid
// built from the same metadata against both.
import { describe, expect, it } from "vitest";
import type { TileInfo } from "../src/api/types";
import { imageTileGrid, tileAt, tileCounts, tilePixelBounds, tileScale, tileUrl } from "../src/image/tiles";
import { imageToMap, mapToImage } from "../src/image/window";

/** A 1200 x 1600 image (samples x lines): max zoom 3 (1600 / 256 > 4). */
const INFO: TileInfo = {
  width: 1200,
  height: 1600,
  tile_size: 256,
  max_zoom: 3,
  resolutions: [8, 4, 2, 1],
  url: "/api/products/p1/tiles/{z}/{x}/{y}.png",
  stretch: { low: 10, high: 200 },
};

describe("tile coordinates", () => {
  it("uses r = 2**(Z - z) image pixels per tile pixel", () => {
    expect([0, 1, 2, 3].map((z) => tileScale(INFO, z))).toEqual(INFO.resolutions);
  });

  it("counts ceil(size / (256 r)) tiles per axis", () => {
    expect(tileCounts(INFO, 3)).toEqual([5, 7]);
    expect(tileCounts(INFO, 0)).toEqual([1, 1]);
  });

  it("covers columns [x 256 r, (x + 1) 256 r) and rows from the top, clipped to the image", () => {
    expect(tilePixelBounds(INFO, 3, 1, 2)).toEqual([256, 512, 512, 768]);
    expect(tilePixelBounds(INFO, 2, 2, 3)).toEqual([1024, 1536, 1200, 1600]);
    expect(tileAt(INFO, 3, 256, 511.9)).toEqual([1, 1]);
    expect(tileAt(INFO, 1, 1199, 1599)).toEqual([1, 1]);
  });

  it("fills the URL template, with the stretch as a query", () => {
    expect(tileUrl(INFO, 2, 1, 3)).toBe("/api/products/p1/tiles/2/1/3.png");
    expect(tileUrl(INFO, 2, 1, 3, { low: 5, high: 250 })).toBe("/api/products/p1/tiles/2/1/3.png?low=5&high=250");
  });
});

describe("the OpenLayers tile grid of the pyramid", () => {
  const grid = imageTileGrid(INFO);

  it("gives each tile the map extent of its image pixels (image y down = map -y)", () => {
    for (const [z, x, y] of [[3, 1, 2], [2, 0, 0], [0, 0, 0], [1, 1, 1]]) {
      const [x0, y0, x1, y1] = tilePixelBounds({ ...INFO, width: Infinity, height: Infinity }, z, x, y);
      const [topLeftX, topLeftY] = imageToMap([x0, y0]);
      const [bottomRightX, bottomRightY] = imageToMap([x1, y1]);
      expect(grid.getTileCoordExtent([z, x, y])).toEqual([topLeftX, bottomRightY, bottomRightX, topLeftY]);
    }
  });

  it("finds the tile holding an image pixel as the server numbers it", () => {
    for (const [px, py] of [[300.5, 700.5], [0.5, 0.5], [1199.5, 1599.5]]) {
      for (const z of [0, 1, 2, 3]) {
        const coord = grid.getTileCoordForCoordAndZ(imageToMap([px, py]), z);
        expect(coord.slice(1)).toEqual(tileAt(INFO, z, px, py));
      }
    }
  });

  it("has one zoom level per resolution, the last at one image pixel per screen pixel", () => {
    expect(grid.getResolutions()).toEqual([8, 4, 2, 1]);
    expect(mapToImage(imageToMap([12.5, 30.5]))).toEqual([12.5, 30.5]);
  });
});
