// Side panels of the catalog: the selected product's details and the selected pair's score
// explained term by term (value x weight = contribution, with the reason).
import type { PairDetail, Product } from "../api/types";
import { h } from "../ui/dom";
import { cameraFacts } from "./camera";
import { num, percent, utc } from "../ui/format";

function definitions(entries: [string, string | number][]): HTMLDListElement {
  return h("dl", { class: "facts" }, ...entries.flatMap(([term, value]) => [h("dt", {}, term), h("dd", {}, value)]));
}

export function productPanel(product: Product): HTMLElement {
  return h("section", { "aria-label": "Selected product" },
    h("h3", {}, product.id),
    definitions([
      ["Level", product.processing_level],
      ["Start", utc(product.start_utc)],
      ["Stop", utc(product.stop_utc)],
      ["Orbit", product.orbit_number ?? "–"],
      ["Lines × samples", `${product.lines} × ${product.samples}`],
      ["Pixel resolution (m)", num(product.pixel_resolution_m, 3)],
      ["Altitude (km)", num(product.altitude_m === null ? null : product.altitude_m / 1000, 2)],
      ["Roll / pitch / yaw (°)", `${num(product.roll_deg)} / ${num(product.pitch_deg)} / ${num(product.yaw_deg)}`],
      ["Sun elevation / azimuth (°)", `${num(product.sun_elevation_deg)} / ${num(product.sun_azimuth_deg)}`],
      ["Orbit direction", product.orbit_direction ?? "–"],
      ["Image", product.image_status],
      ...cameraFacts(product),
      ["Missing label fields", product.missing.length ? product.missing.join(", ") : "none"],
    ]),
    h("p", {}, h("a", { href: `index.html?product=${encodeURIComponent(product.id)}&sel=${encodeURIComponent(product.id)}&status=all`, "aria-label": `Pairs with ${product.id}` }, "Pairs with this product")));
}

export function pairPanel(pair: PairDetail): HTMLElement {
  const terms = h("table", { class: "terms" },
    h("caption", {}, `Score ${num(pair.score, 3)} = sum of value × weight`),
    h("thead", {}, h("tr", {}, ...["Term", "Value", "Weight", "Contribution", "Why"].map((t) => h("th", { scope: "col" }, t)))),
    h("tbody", {}, ...pair.terms.map((term) => h("tr", {},
      h("th", { scope: "row" }, term.name.replace(/_/g, " ")),
      h("td", {}, num(term.value, 3)),
      h("td", {}, num(term.weight, 2)),
      h("td", {}, h("span", { class: "bar", style: `--w: ${Math.round(term.contribution * 100)}%` }), num(term.contribution, 3)),
      h("td", {}, term.reason)))));
  const error = (value: number | null, digits: number) => (value === null ? "" : ` ± ${num(value, digits)}`);
  return h("section", { "aria-label": `Pair ${pair.id}` },
    h("h3", {}, `Pair ${pair.id}`, pair.recommended ? h("span", { class: "badge" }, "recommended") : null,
      !pair.candidate ? h("span", { class: "badge bad" }, "rejected") : null),
    h("p", {}, h("a", { class: "button", href: `pair.html?id=${pair.id}` }, "Open the pair: draw the crop windows")),
    terms,
    pair.rejections.length ? h("div", { class: "rejections" }, h("h4", {}, "Rejected because"), h("ul", {}, ...pair.rejections.map((r) => h("li", {}, r)))) : null,
    pair.flags.length ? h("div", { class: "flags" }, h("h4", {}, "Risks"), h("ul", {}, ...pair.flags.map((f) => h("li", {}, f)))) : null,
    definitions([
      ["Left", pair.left_id],
      ["Right", pair.right_id],
      ["B/H", `${num(pair.b_over_h, 3)}${error(pair.b_over_h_error, 3)}`],
      ["Convergence (°)", `${num(pair.convergence_deg, 2)}${error(pair.convergence_error_deg, 2)} (2 arctan(B/H / 2) = ${num(pair.convergence_approx_deg, 2)})`],
      ["Expected precision (m)", num(pair.expected_precision_m, 3)],
      ["Overlap", `${percent(pair.overlap_fraction, 1)} (${num(pair.overlap_area_m2 / 1e6, 4)} km²)`],
      ["Baseline / height (km)", `${num(pair.baseline_m / 1000, 2)} / ${num(pair.height_m / 1000, 2)}`],
      ["GSD (m)", `${num(pair.gsd1_m, 3)} and ${num(pair.gsd2_m, 3)}`],
      ["Time gap", `${num(pair.time_gap_hours, 2)} h (${pair.orbit_gap} orbit(s))`],
      ["Geometry from", pair.geometry_source === "isd" ? "the cameras (ISD)" : "the labels only"],
    ]));
}
