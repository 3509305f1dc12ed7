// Pure maths of the swipe comparison: the part of a map's viewport (CSS pixels, origin at
// the top-left corner) where the layer on top is shown, right of a vertical divide placed at
// a fraction of the width; and the keyboard steps of the divide.

export type Pixel = [number, number];

/** Clamp to [0, 1] (NaN to 0.5). */
export function clampFraction(fraction: number): number {
  if (Number.isNaN(fraction)) return 0.5;
  return Math.min(1, Math.max(0, fraction));
}

/** The corners (top-left, top-right, bottom-right, bottom-left, CSS pixels) of the area
 * right of the divide at ``fraction`` of a ``width`` x ``height`` viewport. */
export function swipeClip(fraction: number, width: number, height: number): Pixel[] {
  const x = clampFraction(fraction) * width;
  return [[x, 0], [width, 0], [width, height], [x, height]];
}

/** The divide's x (CSS pixels) in a viewport ``width`` wide. */
export const divideX = (fraction: number, width: number): number => clampFraction(fraction) * width;
