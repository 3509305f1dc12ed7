// Markers stamped into a pixel buffer: the catalog map draws thousands of footprint dots a
// frame, and in a browser without a GPU one canvas drawImage per dot costs more than
// blending the marker's few hundred pixels in a typed array; the markers themselves (a
// disc and its outline, one per colour of the ramp) are rasterised here too, without a
// canvas. Buffers hold premultiplied
// RGBA, one 32-bit word a pixel (R in the low byte: the byte order of ImageData on the
// little-endian machines browsers run on), rows top to bottom; positions are device pixels.

/** A marker's drawn pixels: their offsets (x, y from its top left corner) and their
 * premultiplied RGBA words. */
export interface Marker {
  size: number;
  x: Int32Array;
  y: Int32Array;
  words: Uint32Array;
}

/** ``value`` * ``scale`` / 255, rounded, for 0 <= value, scale <= 255. */
const scaled = (value: number, scale: number) => {
  const product = value * scale + 128;
  return (product + (product >> 8)) >> 8;
};

const word = (r: number, g: number, b: number, a: number) => (r | (g << 8) | (b << 16) | (a << 24)) >>> 0;

/** The marker of a ``size`` x ``size`` straight (not premultiplied) RGBA image, as a
 * canvas's getImageData gives it; fully transparent pixels are left out. */
export function markerOf(pixels: Uint8ClampedArray, size: number): Marker {
  const kept: number[] = [];
  for (let p = 0; p < size * size; p += 1) if (pixels[4 * p + 3] > 0) kept.push(p);
  const alpha = Uint8Array.from(kept, (p) => pixels[4 * p + 3]);
  const words = Uint32Array.from(kept, (p, k) =>
    word(scaled(pixels[4 * p], alpha[k]), scaled(pixels[4 * p + 1], alpha[k]), scaled(pixels[4 * p + 2], alpha[k]), alpha[k]));
  return { size, x: Int32Array.from(kept, (p) => p % size), y: Int32Array.from(kept, (p) => Math.floor(p / size)), words };
}

/** Blend ``marker`` under ``target`` (premultiplied words, ``width`` x ``height``) with
 * its top left corner at device pixel (``left``, ``top``): markers stamped topmost first
 * give what drawing them bottom first would, and a pixel already opaque costs one test
 * (where thousands of dots overlap, most do). Pixels off the buffer are skipped. */
export function stampUnder(target: Uint32Array, width: number, height: number, marker: Marker, left: number, top: number): void {
  const { x, y, words } = marker;
  const inside = left >= 0 && top >= 0 && left + marker.size <= width && top + marker.size <= height;
  for (let k = 0; k < x.length; k += 1) {
    const column = left + x[k];
    const row = top + y[k];
    if (!inside && (column < 0 || row < 0 || column >= width || row >= height)) continue;
    const i = row * width + column;
    const over = target[i];
    const covered = over >>> 24;
    if (covered === 255) continue;
    if (covered === 0) {
      target[i] = words[k];
      continue;
    }
    const keep = 255 - covered;
    const under = words[k];
    target[i] = word(
      (over & 255) + scaled(under & 255, keep),
      ((over >>> 8) & 255) + scaled((under >>> 8) & 255, keep),
      ((over >>> 16) & 255) + scaled((under >>> 16) & 255, keep),
      covered + scaled(under >>> 24, keep),
    );
  }
}

/** The straight value of the channel at bit ``shift`` of premultiplied ``value`` of alpha ``a``. */
const straight = (value: number, shift: number, a: number) => Math.min(255, Math.round((((value >>> shift) & 255) * 255) / a));

/** ``pixels`` (premultiplied words) as straight RGBA (what ImageData holds), in place. */
export function unpremultiply(pixels: Uint32Array): void {
  for (let i = 0; i < pixels.length; i += 1) {
    const value = pixels[i];
    const a = value >>> 24;
    if (a === 0 || a === 255) continue;
    pixels[i] = word(straight(value, 0, a), straight(value, 8, a), straight(value, 16, a), a);
  }
}

/** The red, green and blue (0..255) of a CSS colour written "#rrggbb" or "rgb(r, g, b)". */
export function colorChannels(color: string): [number, number, number] {
  const hex = /^#([0-9a-f]{2})([0-9a-f]{2})([0-9a-f]{2})$/i.exec(color);
  if (hex) return [parseInt(hex[1], 16), parseInt(hex[2], 16), parseInt(hex[3], 16)];
  const rgb = /^rgb\(\s*(\d+)\s*,\s*(\d+)\s*,\s*(\d+)\s*\)$/.exec(color);
  if (rgb) return [Number(rgb[1]), Number(rgb[2]), Number(rgb[3])];
  throw new Error(`not a colour the footprint dots can use: ${color}`);
}

/** A dot of ``color``, ``radius`` CSS pixels, outlined in white (opacity 0.9, ``outline``
 * CSS pixels wide, centred on the disc's edge), at ``ratio`` device pixels per CSS pixel:
 * a marker of side ceil(2 * ``half`` * ratio) device pixels with the dot at its centre.
 * Each pixel's coverage is its centre's distance from the edge (antialiased over a pixel). */
export function dotMarker(color: string, radius: number, outline: number, half: number, ratio: number): Marker {
  const [r, g, b] = colorChannels(color);
  const size = Math.ceil(2 * half * ratio);
  const pixels = new Uint8ClampedArray(4 * size * size);
  const coverage = (reach: number) => Math.min(1, Math.max(0, reach + 0.5 / ratio) * ratio);
  for (let row = 0; row < size; row += 1) {
    for (let column = 0; column < size; column += 1) {
      const distance = Math.hypot((column + 0.5) / ratio - half, (row + 0.5) / ratio - half);
      const disc = coverage(radius - distance);
      const ring = 0.9 * coverage(outline / 2 - Math.abs(distance - radius));
      const alpha = ring + disc * (1 - ring);
      if (alpha <= 0) continue;
      const p = 4 * (row * size + column);
      const mix = (channel: number) => (255 * ring + channel * disc * (1 - ring)) / alpha;
      pixels.set([mix(r), mix(g), mix(b), 255 * alpha], p);
    }
  }
  return markerOf(pixels, size);
}
