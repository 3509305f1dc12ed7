// The page header shared by the pages (title, navigation with the current page marked)
// and the alert banner where failures and the server's messages are shown.
import { h } from "./dom";

const PAGES = [
  { page: "catalog", href: "index.html", label: "Catalog" },
  { page: "jobs", href: "jobs.html", label: "Jobs" },
  { page: "review", href: "review.html", label: "Review" },
  { page: "mosaic", href: "mosaic.html", label: "Mosaic" },
  { page: "api", href: "/docs", label: "API" },
];

/** Put the header and the alert banner at the top of the body (body data-page names the
 * current page). */
export function renderHeader(): void {
  const current = document.body.dataset.page;
  const nav = h("nav", { "aria-label": "Pages" },
    ...PAGES.map((p) => h("a", { href: p.href, "aria-current": p.page === current ? "page" : null }, p.label)));
  document.body.prepend(
    h("header", { class: "top" }, h("h1", {}, "OHRC DEM Studio"), nav),
    h("div", { id: "alert", role: "alert", class: "alert", hidden: true }),
  );
}

renderHeader();
