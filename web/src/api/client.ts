// HTTP client of the server's JSON API: one request function whose failures carry the
// server's own message (FastAPI's {"detail": ...}), so pages can show it to the user.

/** A failed API call: the HTTP status and the server's message (or what went wrong). */
export class ApiError extends Error {
  constructor(
    readonly status: number,
    message: string,
    readonly path: string,
  ) {
    super(message);
    this.name = "ApiError";
  }
}

interface ValidationItem {
  loc?: (string | number)[];
  msg?: string;
}

/** The readable message of a FastAPI error body: a string detail as is, a validation list
 * as "field: message" lines (the "body"/"query" prefix dropped). */
export function detailMessage(body: unknown, fallback: string): string {
  const detail = (body as { detail?: unknown } | null)?.detail;
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) {
    return detail
      .map((item: ValidationItem) => {
        const loc = (item.loc ?? []).filter((part) => part !== "body" && part !== "query");
        return loc.length ? `${loc.join(".")}: ${item.msg ?? ""}` : (item.msg ?? "");
      })
      .join("; ");
  }
  return fallback;
}

async function readBody(response: Response): Promise<unknown> {
  const text = await response.text();
  if (!text) return null;
  try {
    return JSON.parse(text);
  } catch {
    return text;
  }
}

/** Fetch ``path`` (relative to the site) and parse its JSON; throw ApiError with the
 * server's message on an HTTP error or when the server cannot be reached. */
export async function request<T>(path: string, init: RequestInit = {}): Promise<T> {
  let response: Response;
  try {
    response = await fetch(path, {
      ...init,
      headers: { Accept: "application/json", ...(init.headers ?? {}) },
    });
  } catch (error) {
    throw new ApiError(0, `the server did not answer ${path}: ${String(error)}`, path);
  }
  const body = await readBody(response);
  if (!response.ok) {
    const fallback = `${response.status} ${response.statusText} from ${path}`;
    const message = detailMessage(body, fallback);
    const signIn = response.status === 401 && !message.includes("/login") ? " (sign in at /login)" : "";
    throw new ApiError(response.status, `${message}${signIn}`, path);
  }
  return body as T;
}

/** POST/PUT ``body`` as JSON. */
export function send<T>(path: string, body: unknown, method = "POST"): Promise<T> {
  return request<T>(path, {
    method,
    body: JSON.stringify(body),
    headers: { "Content-Type": "application/json" },
  });
}

/** A query string from the defined entries of ``params`` ("" when none). */
export function queryString(params: Record<string, string | number | boolean | undefined | null>): string {
  const search = new URLSearchParams();
  for (const [key, value] of Object.entries(params)) {
    if (value !== undefined && value !== null && value !== "") search.set(key, String(value));
  }
  const text = search.toString();
  return text ? `?${text}` : "";
}
