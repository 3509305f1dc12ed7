// The one state of a crop window that its views (the rectangle on the image viewer, the
// numeric fields, the URL) share: each view sets it and listens to it; a change is announced
// with its origin so that the view that made it does not write it back over its own input.
import { sameWindow, windowProblem, type ImageSize, type Window } from "./window";

export type WindowOrigin = "map" | "fields" | "proposal" | "roi" | "url" | "overlap";

export type WindowListener = (window: Window | null, origin: WindowOrigin) => void;

export class WindowModel {
  private current: Window | null = null;
  private readonly listeners: WindowListener[] = [];

  constructor(
    readonly label: string,
    readonly size: ImageSize,
  ) {}

  get window(): Window | null {
    return this.current;
  }

  /** Change the window (null clears it); listeners hear of real changes only. */
  set(window: Window | null, origin: WindowOrigin): void {
    if (sameWindow(window, this.current)) return;
    this.current = window === null ? null : { ...window };
    for (const listener of this.listeners) listener(this.current, origin);
  }

  onChange(listener: WindowListener): void {
    this.listeners.push(listener);
  }

  /** Why the window cannot be submitted: missing, or outside the image; null when it can. */
  problem(): string | null {
    if (this.current === null) return `${this.label}: draw it on the image or type its x, y, width, height`;
    return windowProblem(this.current, this.size, this.label);
  }
}
