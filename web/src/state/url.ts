// Page state in the URL's query string, so that a view can be shared or bookmarked:
// pages read their state from it at load and write every change back (replaceState, so
// that the back button leaves the page rather than undoing each keystroke).

export type QueryChanges = Record<string, string | number | null | undefined>;

/** ``search`` with ``changes`` applied: null, undefined or "" removes a key; keys sorted. */
export function mergeQuery(search: string, changes: QueryChanges): string {
  const params = new URLSearchParams(search);
  for (const [key, value] of Object.entries(changes)) {
    if (value === null || value === undefined || value === "") params.delete(key);
    else params.set(key, String(value));
  }
  params.sort();
  const text = params.toString();
  return text ? `?${text}` : "";
}

/** Write ``changes`` into the address bar without reloading. */
export function updateUrl(changes: QueryChanges): void {
  const search = mergeQuery(window.location.search, changes);
  if (search !== window.location.search) {
    window.history.replaceState(null, "", `${window.location.pathname}${search}${window.location.hash}`);
  }
}

export function urlParams(): URLSearchParams {
  return new URLSearchParams(window.location.search);
}

/** A finite number from a query value, else null. */
export function numberParam(params: URLSearchParams, key: string): number | null {
  const text = params.get(key);
  if (text === null || text.trim() === "") return null;
  const value = Number(text);
  return Number.isFinite(value) ? value : null;
}
