// Rendered pieces of the review page: the validation table, a colour legend, the profile's
// figures and the list of saved profiles.
import { h } from "../ui/dom";
import { num } from "../ui/format";
import type { Legend, ProfileFigures, SavedProfile } from "./api";
import { validationRows } from "./choose";

/** The job's validation figures as a table (a note when the job did not validate). */
export function validationTable(validation: Record<string, unknown> | null): HTMLElement {
  if (!validation) return h("p", { class: "note" }, "No validation figures: the job ran no validate stage, or this is not a job DEM.");
  const rows = validationRows(validation);
  return h("table", { class: "figures", id: "validation-table" },
    h("caption", {}, "Validation against the reference (native posting)"),
    h("tbody", {}, ...rows.map((row) => h("tr", { "data-figure": row.key },
      h("th", { scope: "row" }, row.label),
      h("td", {}, row.unit === "%" ? (row.value === null ? "–" : `${num(row.value * 100, 2)} %`) : `${num(row.value, 3)} ${row.unit}`)))));
}

/** A horizontal colour bar of the legend's stops with its limits and units. */
export function legendBar(legend: Legend, title: string): HTMLElement {
  const span = legend.max - legend.min || 1;
  const gradient = legend.stops.map((stop) => `${stop.color} ${(((stop.value - legend.min) / span) * 100).toFixed(1)}%`).join(", ");
  const unit = legend.units ? ` ${legend.units}` : "";
  return h("figure", { class: "colorbar", "data-style": legend.style },
    h("figcaption", {}, title),
    h("div", { class: "colorbar-ramp", style: `background: linear-gradient(to right, ${gradient})`, role: "img",
      "aria-label": `${legend.style} scale from ${num(legend.min, 2)} to ${num(legend.max, 2)}${unit}` }),
    h("div", { class: "colorbar-limits" }, h("span", {}, `${num(legend.min, 2)}${unit}`), h("span", {}, `${num(legend.max, 2)}${unit}`)));
}

/** RMSE, bias and NMAD (and the sample count and length) of a profile. */
export function profileFigures(figures: ProfileFigures): HTMLElement {
  const items: [string, string, string][] = [
    ["rmse", "RMSE", `${num(figures.rmse, 3)} m`],
    ["bias", "Bias", `${num(figures.bias, 3)} m`],
    ["nmad", "NMAD", `${num(figures.nmad, 3)} m`],
    ["count", "Samples compared", String(figures.count)],
    ["length", "Length", `${num(figures.length_m, 1)} m`],
  ];
  return h("dl", { class: "facts", id: "profile-figures" },
    ...items.flatMap(([key, term, value]) => [h("dt", {}, term), h("dd", { "data-figure": key }, value)]));
}

export interface SavedActions {
  show: (profile: SavedProfile) => void;
  remove: (profile: SavedProfile) => void;
}

/** The saved profiles, each with Show and Delete buttons. */
export function savedList(profiles: SavedProfile[], actions: SavedActions): HTMLElement[] {
  if (!profiles.length) return [h("li", { class: "note" }, "No saved profiles.")];
  return profiles.map((profile) => {
    const show = h("button", { type: "button", "aria-label": `Show profile ${profile.name}` }, "Show");
    const remove = h("button", { type: "button", class: "danger", "aria-label": `Delete profile ${profile.name}` }, "Delete");
    show.addEventListener("click", () => actions.show(profile));
    remove.addEventListener("click", () => actions.remove(profile));
    return h("li", { "data-profile": profile.id }, h("span", {}, `${profile.name} (${profile.line.length} vertices)`), show, remove);
  });
}
