// The catalog map's footprint dots: markers rasterised without a canvas and blended into a
// premultiplied pixel buffer (source over), checked against closed-form values.
import { describe, expect, it } from "vitest";
import { colorChannels, dotMarker, markerOf, stampUnder, unpremultiply } from "../src/catalog/dotStamp";

const rgba = (word: number) => [word & 255, (word >>> 8) & 255, (word >>> 16) & 255, word >>> 24];

describe("the footprint dots", () => {
  it("read the ramp's and the categories' colours and refuse others", () => {
    expect(colorChannels("rgb(12, 200, 7)")).toEqual([12, 200, 7]);
    expect(colorChannels("#c0392b")).toEqual([192, 57, 43]);
    expect(() => colorChannels("rgba(1, 2, 3, 0.5)")).toThrow(/not a colour/);
  });

  it("rasterise an opaque disc in its colour, a white outline at its edge and nothing in the corners", () => {
    const marker = dotMarker("rgb(200, 40, 10)", 5, 1.5, 7, 1);
    expect(marker.size).toBe(14);
    const at = (x: number, y: number) => {
      const k = [...marker.x].findIndex((mx, i) => mx === x && marker.y[i] === y);
      return k < 0 ? null : rgba(marker.words[k]);
    };
    expect(at(7, 7)).toEqual([200, 40, 10, 255]); // centre: 0.7 px from the centre point
    // Pixel (7, 1): its centre 5.523 px from the dot's, past the disc (5 px, antialiased
    // over half a pixel), 0.523 px from the outline's middle: white at 0.9 x 0.727 of the
    // 1.5 px outline's coverage, premultiplied.
    for (const channel of at(7, 1)!) expect(Math.abs(channel - 0.9 * (0.75 + 0.5 - (Math.hypot(0.5, 5.5) - 5)) * 255)).toBeLessThan(1);
    expect(at(0, 0)).toBeNull(); // 9.2 px away
    expect(dotMarker("rgb(200, 40, 10)", 5, 1.5, 7, 2).size).toBe(28);
  });

  it("blend under in premultiplied words, topmost first, as drawing bottom first would", () => {
    const half = markerOf(new Uint8ClampedArray([255, 0, 0, 128]), 1);
    const opaque = markerOf(new Uint8ClampedArray([0, 0, 255, 255]), 1);
    const target = new Uint32Array(1);
    stampUnder(target, 1, 1, half, 0, 0);
    expect(rgba(target[0])).toEqual([128, 0, 0, 128]);
    stampUnder(target, 1, 1, half, 0, 0);
    expect(rgba(target[0])).toEqual([192, 0, 0, 192]); // 128 + 128 x 127 / 255
    stampUnder(target, 1, 1, opaque, 0, 0);
    // Bottom first: blue, then half red over it twice: blue 255 x (127 / 255)^2 = 63.25.
    expect(rgba(target[0])).toEqual([192, 0, 63, 255]);
    stampUnder(target, 1, 1, half, 0, 0); // under an opaque pixel: hidden
    expect(rgba(target[0])).toEqual([192, 0, 63, 255]);
  });

  it("clip a marker at the buffer's edges without wrapping into the next row", () => {
    const square = markerOf(new Uint8ClampedArray(Array.from({ length: 9 }, () => [10, 20, 30, 255]).flat()), 3);
    const target = new Uint32Array(16); // 4 x 4
    stampUnder(target, 4, 4, square, -2, -1);
    const drawn = [...target].map((word, i) => (word ? i : -1)).filter((i) => i >= 0);
    expect(drawn).toEqual([0, 4]); // column 0 of rows 0 and 1
    stampUnder(target, 4, 4, square, 3, 3);
    expect(target[15]).not.toBe(0);
    expect(target.filter((word) => word !== 0).length).toBe(3);
  });

  it("give ImageData's straight colours back from premultiplied ones", () => {
    const pixels = new Uint32Array([(64 | (32 << 8) | (0 << 16) | (128 << 24)) >>> 0, 0, 0xff0a141e]);
    unpremultiply(pixels);
    expect(rgba(pixels[0])).toEqual([128, 64, 0, 128]);
    expect(pixels[1]).toBe(0);
    expect(rgba(pixels[2])).toEqual([0x1e, 0x14, 0x0a, 255]);
  });
});
