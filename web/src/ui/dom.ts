// Small DOM helpers shared by the pages: element creation, the error banner, busy state.
import { ApiError } from "../api/client";

type Attributes = Record<string, string | number | boolean | undefined | null>;
type Child = Node | string | number | null | undefined | false;

/** An element with attributes (false/null/undefined left out; true as "") and children. */
export function h<K extends keyof HTMLElementTagNameMap>(
  tag: K,
  attributes: Attributes = {},
  ...children: Child[]
): HTMLElementTagNameMap[K] {
  const element = document.createElement(tag);
  for (const [name, value] of Object.entries(attributes)) {
    if (value === false || value === null || value === undefined) continue;
    element.setAttribute(name, value === true ? "" : String(value));
  }
  for (const child of children) {
    if (child === null || child === undefined || child === false) continue;
    element.append(child instanceof Node ? child : String(child));
  }
  return element;
}

export const SVG_NS = "http://www.w3.org/2000/svg";

/** An SVG element with attributes and, optionally, its text. */
export function svgNode<K extends keyof SVGElementTagNameMap>(
  tag: K,
  attributes: Record<string, string | number>,
  text?: string,
): SVGElementTagNameMap[K] {
  const node = document.createElementNS(SVG_NS, tag);
  for (const [name, value] of Object.entries(attributes)) node.setAttribute(name, String(value));
  if (text !== undefined) node.textContent = text;
  return node;
}

export function byId<T extends HTMLElement = HTMLElement>(id: string): T {
  const element = document.getElementById(id);
  if (!element) throw new Error(`the page has no element #${id}`);
  return element as T;
}

/** The message to show for a failure: the server's own words for an API error. */
export function errorText(error: unknown): string {
  if (error instanceof ApiError) return error.message;
  if (error instanceof Error) return error.message;
  return String(error);
}

/** Show ``message`` in the page's alert banner (#alert, role="alert"); "" hides it. */
export function showAlert(message: string, context = ""): void {
  const banner = byId("alert");
  banner.textContent = context && message ? `${context}: ${message}` : message;
  banner.hidden = message === "";
}

/** Run an async action; show its failure in the alert banner with ``context``. */
export async function reporting<T>(context: string, action: () => Promise<T>): Promise<T | undefined> {
  try {
    return await action();
  } catch (error) {
    showAlert(errorText(error), context);
    return undefined;
  }
}

/** Replace the children of ``element``. */
export function fill(element: Element, ...children: Child[]): void {
  element.replaceChildren();
  for (const child of children) {
    if (child === null || child === undefined || child === false) continue;
    element.append(child instanceof Node ? child : String(child));
  }
}

/** A function that runs ``action`` once ``delayMs`` after the last call. */
export function debounce<A extends unknown[]>(action: (...args: A) => void, delayMs: number): (...args: A) => void {
  let timer: number | undefined;
  return (...args: A) => {
    window.clearTimeout(timer);
    timer = window.setTimeout(() => action(...args), delayMs);
  };
}
