// The comparison on the left map: the reference layer laid over the DEM layer, hidden
// ("side by side": the reference is on the right map), clipped right of a swipe divide, or
// blended at an opacity.
import type OlMap from "ol/Map";
import type TileLayer from "ol/layer/Tile";
import type RenderEvent from "ol/render/Event";
import { getRenderPixel } from "ol/render";
import type XYZ from "ol/source/XYZ";
import { clampFraction, swipeClip } from "./swipe";

export type CompareMode = "side" | "swipe" | "blend";

export class Comparison {
  private mode: CompareMode = "side";
  private fraction = 0.5;

  constructor(
    private readonly map: OlMap,
    private readonly overlay: TileLayer<XYZ>,
  ) {
    overlay.setVisible(false);
    overlay.on("prerender", (event) => this.clip(event));
    overlay.on("postrender", (event) => {
      if (this.mode === "swipe") (event.context as CanvasRenderingContext2D).restore();
    });
  }

  /** Switch mode; ``opacity`` (0..1) applies to the blend, ``fraction`` to the swipe. */
  set(mode: CompareMode, fraction: number, opacity: number): void {
    this.mode = mode;
    this.fraction = clampFraction(fraction);
    this.overlay.setVisible(mode !== "side");
    this.overlay.setOpacity(mode === "blend" ? clampFraction(opacity) : 1);
    this.map.render();
  }

  private clip(event: RenderEvent): void {
    if (this.mode !== "swipe") return;
    const context = event.context as CanvasRenderingContext2D;
    const [width, height] = this.map.getSize() ?? [0, 0];
    const corners = swipeClip(this.fraction, width, height).map((pixel) => getRenderPixel(event, pixel));
    context.save();
    context.beginPath();
    context.moveTo(corners[0][0], corners[0][1]);
    for (const [x, y] of corners.slice(1)) context.lineTo(x, y);
    context.closePath();
    context.clip();
  }
}
