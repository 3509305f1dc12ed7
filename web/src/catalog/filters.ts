// The candidate filters: each is a labelled number field whose URL key is the API's own
// query parameter of GET /api/pairs (b_over_h_min, convergence_deg_max, ...), so the page's
// URL and the API query are the same words.
import { h } from "../ui/dom";

export interface RangeFilter {
  key: string;
  label: string;
  step: string;
  hint: string;
}

export const RANGE_FILTERS: RangeFilter[] = [
  { key: "b_over_h_min", label: "B/H at least", step: "0.05", hint: "base-to-height ratio; recommended 0.3 to 0.9" },
  { key: "b_over_h_max", label: "B/H at most", step: "0.05", hint: "base-to-height ratio" },
  { key: "convergence_deg_min", label: "Convergence at least (°)", step: "1", hint: "angle between the two view rays" },
  { key: "convergence_deg_max", label: "Convergence at most (°)", step: "1", hint: "angle between the two view rays" },
  { key: "overlap_fraction_min", label: "Overlap at least (0–1)", step: "0.05", hint: "fraction of the smaller footprint" },
  { key: "incidence_diff_deg_max", label: "Sun incidence difference at most (°)", step: "1", hint: "similar shading" },
  { key: "sun_azimuth_diff_deg_max", label: "Sun azimuth difference at most (°)", step: "1", hint: "shadows falling the same way" },
  { key: "time_gap_hours_max", label: "Time gap at most (h)", step: "1", hint: "between the two acquisitions" },
];

export const STATUS_VALUES = ["candidate", "all", "rejected"] as const;

/** The API query of the filters set in ``params`` (unknown or empty keys left out). */
export function pairQuery(params: URLSearchParams): Record<string, string> {
  const query: Record<string, string> = {};
  for (const filter of RANGE_FILTERS) {
    const value = params.get(filter.key);
    if (value !== null && value.trim() !== "" && Number.isFinite(Number(value))) query[filter.key] = value.trim();
  }
  const status = params.get("status");
  if (status && (STATUS_VALUES as readonly string[]).includes(status)) query.status = status;
  if (params.get("recommended") === "true") query.recommended = "true";
  for (const key of ["bbox", "product", "site"]) {
    const value = params.get(key);
    if (value) query[key] = value;
  }
  query.sort = params.get("sort") || "-score";
  return query;
}

/** The filter form's fields, filled from ``params``; ``changed(key, value)`` on each edit. */
export function filterFields(params: URLSearchParams, changed: (key: string, value: string) => void): HTMLElement[] {
  const fields = RANGE_FILTERS.map((filter) => {
    const input = h("input", {
      type: "number",
      id: `filter-${filter.key}`,
      name: filter.key,
      step: filter.step,
      inputmode: "decimal",
      value: params.get(filter.key) ?? "",
      title: filter.hint,
    });
    input.addEventListener("change", () => changed(filter.key, input.value));
    return h("div", { class: "field" }, h("label", { for: input.id }, filter.label), input);
  });
  const status = h("select", { id: "filter-status", name: "status" },
    ...STATUS_VALUES.map((value) => h("option", { value, selected: (params.get("status") ?? "candidate") === value }, value)));
  status.addEventListener("change", () => changed("status", status.value === "candidate" ? "" : status.value));
  const recommended = h("input", { type: "checkbox", id: "filter-recommended", checked: params.get("recommended") === "true" });
  recommended.addEventListener("change", () => changed("recommended", recommended.checked ? "true" : ""));
  return [
    h("div", { class: "field" }, h("label", { for: "filter-status" }, "Pairs"), status),
    ...fields,
    h("div", { class: "field check" }, recommended, h("label", { for: "filter-recommended" }, "Recommended only")),
  ];
}
