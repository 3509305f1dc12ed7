// The ranked candidate table: one row per pair with its key figures, sortable by any column
// (buttons in the headers, aria-sort on the sorted one), paged by the API.
import type { Page, Pair } from "../api/types";
import { h } from "../ui/dom";
import { num, percent } from "../ui/format";

interface Column {
  key: string;
  label: string;
  title: string;
  cell: (pair: Pair) => string;
}

/** A product id as its acquisition time and kind, e.g. "2024-02-17 06:22:26 nrp". */
export function shortId(id: string): string {
  const match = /^ch2_ohr_(\w{3})_(\d{4})(\d\d)(\d\d)T(\d\d)(\d\d)(\d\d)/.exec(id);
  return match ? `${match[2]}-${match[3]}-${match[4]} ${match[5]}:${match[6]}:${match[7]} ${match[1]}` : id;
}

const COLUMNS: Column[] = [
  { key: "score", label: "Score", title: "0 to 1, the sum of the terms' contributions", cell: (p) => num(p.score, 3) },
  { key: "left_id", label: "Left", title: "left product", cell: (p) => shortId(p.left_id) },
  { key: "right_id", label: "Right", title: "right product", cell: (p) => shortId(p.right_id) },
  { key: "b_over_h", label: "B/H", title: "base-to-height ratio", cell: (p) => num(p.b_over_h, 3) },
  { key: "convergence_deg", label: "Conv. (°)", title: "convergence angle", cell: (p) => num(p.convergence_deg, 1) },
  { key: "overlap_fraction", label: "Overlap", title: "of the smaller footprint", cell: (p) => percent(p.overlap_fraction) },
  { key: "incidence_diff_deg", label: "Δ incidence (°)", title: "sun incidence difference", cell: (p) => num(p.incidence_diff_deg, 1) },
  { key: "sun_azimuth_diff_deg", label: "Δ sun az. (°)", title: "sun azimuth difference", cell: (p) => num(p.sun_azimuth_diff_deg, 1) },
  { key: "time_gap_hours", label: "Gap (h)", title: "time between the acquisitions", cell: (p) => num(p.time_gap_hours, 1) },
  { key: "expected_precision_m", label: "EP (m)", title: "expected height precision", cell: (p) => num(p.expected_precision_m, 3) },
  { key: "dem_posting_m", label: "Posting (m)", title: "expected DEM posting", cell: (p) => num(p.dem_posting_m, 2) },
];

export interface PairTableEvents {
  sort: (sort: string) => void;
  explain: (pair: Pair) => void;
  page: (offset: number) => void;
}

/** Fill ``table`` with the page of pairs, sorted by ``sort`` ("-" first: descending). */
export function renderPairTable(table: HTMLTableElement, page: Page<Pair>, sort: string, selected: number | null, events: PairTableEvents): void {
  const sortKey = sort.replace(/^-/, "");
  const descending = sort.startsWith("-");
  const header = h("tr", {}, h("th", { scope: "col", title: "rank in this listing" }, "Rank"),
    h("th", { scope: "col", title: "the pair's id, as on its page and in the API" }, "Pair"),
    ...COLUMNS.map((column) => {
      const sorted = column.key === sortKey;
      const next = sorted && descending ? column.key : `-${column.key}`;
      const button = h("button", { type: "button", class: "sort", title: `sort by ${column.title}`,
        "aria-label": `Sort by ${column.label}${sorted ? (descending ? ", now descending" : ", now ascending") : ""}` },
        column.label, sorted ? (descending ? " ▼" : " ▲") : "");
      button.addEventListener("click", () => events.sort(next));
      return h("th", { scope: "col", "aria-sort": sorted ? (descending ? "descending" : "ascending") : null }, button);
    }),
    h("th", { scope: "col" }, "Verdict"), h("th", { scope: "col" }, "Actions"));
  const rows = page.items.map((pair, i) => {
    const explain = h("button", { type: "button", class: "explain", "aria-label": `Explain the score of pair ${pair.id}` }, "Explain");
    explain.addEventListener("click", () => events.explain(pair));
    const open = h("a", { href: `pair.html?id=${pair.id}`, class: "open", "aria-label": `Open pair ${pair.id}` }, "Open");
    const classes = [pair.id === selected ? "selected" : "", pair.candidate ? "" : "rejected"].join(" ").trim();
    return h("tr", { "data-pair": pair.id, "data-candidate": String(pair.candidate), class: classes || null },
      h("td", {}, page.offset + i + 1),
      h("td", {}, h("a", { href: `pair.html?id=${pair.id}`, class: "pair-id" }, pair.id)),
      ...COLUMNS.map((column) => h("td", { title: column.key.endsWith("_id") ? (pair as unknown as Record<string, string>)[column.key] : null }, column.cell(pair))),
      h("td", { class: "verdict" }, verdict(pair)),
      h("td", { class: "actions" }, explain, " ", open));
  });
  table.replaceChildren(h("caption", {}, `${page.total} pair(s) match`), h("thead", {}, header), h("tbody", {}, ...rows));
  table.dataset.loaded = String(page.items.length);
  const pager = table.nextElementSibling as HTMLElement | null;
  if (pager?.classList.contains("pager")) renderPager(pager, page, events);
}

/** The verdict cell: "rejected" with its reasons, else "recommended" or "candidate", and
 * the number of risk flags (each in words in the tooltip). */
export function verdict(pair: Pick<Pair, "candidate" | "recommended" | "flags" | "rejections">): HTMLElement {
  const flags = pair.flags.length
    ? h("span", { class: "flag-count", title: pair.flags.join("\n") }, ` ⚠ ${pair.flags.length} risk${pair.flags.length > 1 ? "s" : ""}`)
    : null;
  if (!pair.candidate) {
    return h("span", {}, h("span", { class: "badge bad", title: pair.rejections.join("\n") }, "✗ rejected"),
      h("span", { class: "reason" }, ` ${pair.rejections.join("; ")}`), flags);
  }
  return h("span", {}, pair.recommended ? h("span", { class: "badge" }, "✓ recommended") : h("span", { class: "badge neutral" }, "candidate"), flags);
}

function renderPager(pager: HTMLElement, page: Page<Pair>, events: PairTableEvents): void {
  const previous = h("button", { type: "button", disabled: page.offset === 0, "aria-label": "Previous page of pairs" }, "◀ Previous");
  const next = h("button", { type: "button", disabled: page.offset + page.limit >= page.total, "aria-label": "Next page of pairs" }, "Next ▶");
  previous.addEventListener("click", () => events.page(Math.max(0, page.offset - page.limit)));
  next.addEventListener("click", () => events.page(page.offset + page.limit));
  const last = Math.min(page.total, page.offset + page.limit);
  pager.replaceChildren(previous, h("span", {}, page.total ? ` ${page.offset + 1}–${last} of ${page.total} ` : " none "), next);
}
