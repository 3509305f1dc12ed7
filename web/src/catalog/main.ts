// The catalog page: footprint map, product details, candidate filters, ranked pair table and
// the selected pair's score explanation. Every piece of state lives in the URL:
// proj, color, sel (product), pair, view (lon,lat,metres per pixel), offset and the filters
// (the API's own parameter names).
import "ol/ol.css";
import "../styles.css";
import "../ui/header";
import { api } from "../api/endpoints";
import type { FootprintCollection, Page, Pair } from "../api/types";
import { chooseProjection, formatLatitude, formatLongitude, LUNAR_PROJECTIONS, type MapProjectionName } from "../geo/projections";
import { CursorReadout, heightText } from "../geo/readout";
import { describeBox, formatBox, parseBox, parseLonLat } from "../geo/region";
import { numberParam, updateUrl, urlParams } from "../state/url";
import { byId, fill, h, reporting, showAlert } from "../ui/dom";
import { COLOR_ATTRIBUTES, colorFootprints, type ColorAttribute } from "./coloring";
import { filterFields, pairQuery } from "./filters";
import { type BasemapInfo, userBasemapLayer } from "./basemapLayer";
import { FootprintMap, meanLatitude, type Basemap } from "./footprintMap";
import { pairPanel, productPanel } from "./panels";
import { renderPairTable } from "./pairTable";

const PAGE_SIZE = 50;
/** Map scale after "go to" (metres per pixel): a few kilometres across the map. */
const SITE_RESOLUTION_M = 10;
/** Products listed at most by a product search matching several. */
const MAX_CHOICES = 30;

function isProjection(value: string | null): value is MapProjectionName {
  return value !== null && value in LUNAR_PROJECTIONS;
}

function isColor(value: string | null): value is ColorAttribute {
  return value !== null && value in COLOR_ATTRIBUTES;
}

class CatalogPage {
  private readonly map: FootprintMap;
  private pairsRequest = 0;
  /** The basemap the URL asks for (the user's one is offered once the server lists it). */
  private readonly wantedBasemap = urlParams().get("basemap");

  constructor() {
    const params = urlParams();
    const projection = params.get("proj");
    this.map = new FootprintMap(byId("map"), isProjection(projection) ? projection : "equirectangular", (id) => this.selectProduct(id),
      new CursorReadout(byId("cursor-readout"), async ([lon, lat]) => [await api.referenceHeight(lon, lat)],
        ([found]) => heightText(found, "height", "no NAC DTM here")));
    this.buildToolbar();
    fill(byId("filters"), ...filterFields(params, (key, value) => {
      updateUrl({ [key]: value, offset: null });
      void this.loadPairs();
    }));
  }

  /** Keep the view in the URL (from when the URL's own view has been applied). */
  private trackView(): void {
    this.map.map.on("moveend", () => {
      const state = this.map.viewState();
      if (state) updateUrl({ view: `${state.lon.toFixed(5)},${state.lat.toFixed(5)},${state.resolution.toPrecision(4)}` });
    });
  }

  private buildToolbar(): void {
    const params = urlParams();
    const projection = byId<HTMLSelectElement>("projection");
    fill(projection, h("option", { value: "" }, "Automatic"),
      ...Object.entries(LUNAR_PROJECTIONS).map(([name, p]) => h("option", { value: name, selected: params.get("proj") === name }, p.label)));
    projection.addEventListener("change", () => {
      updateUrl({ proj: projection.value });
      this.map.setProjection(isProjection(projection.value) ? projection.value : this.automaticProjection());
      if (!isProjection(projection.value)) this.map.fit();
    });
    const color = byId<HTMLSelectElement>("color-by");
    fill(color, ...Object.entries(COLOR_ATTRIBUTES).map(([name, a]) => h("option", { value: name, selected: params.get("color") === name }, a.label)));
    color.addEventListener("change", () => {
      updateUrl({ color: color.value });
      this.applyColors();
    });
    const draw = byId<HTMLButtonElement>("draw-region");
    draw.addEventListener("click", () => {
      if (this.map.drawing) {
        this.map.stopDrawing();
        draw.setAttribute("aria-pressed", "false");
        return;
      }
      draw.setAttribute("aria-pressed", "true");
      this.map.drawRegion((box) => {
        draw.setAttribute("aria-pressed", "false");
        this.locate({ bbox: formatBox(box) });
      });
    });
    byId("clear-region").addEventListener("click", () => this.locate({ bbox: null }));
    const basemap = byId<HTMLSelectElement>("basemap");
    basemap.value = this.wantedBasemap === "imagery" ? "imagery" : "";
    basemap.addEventListener("change", () => this.applyBasemap());
    if (this.wantedBasemap !== "user") this.applyBasemap();  // "user" once the server offers it
    byId<HTMLFormElement>("go-to").addEventListener("submit", (event) => {
      event.preventDefault();
      const text = byId<HTMLInputElement>("site").value;
      const site = parseLonLat(text);
      if (!site) {
        showAlert(`"${text}" is not a place: give the longitude and latitude in degrees, e.g. 32.1, -69.4`, "Go to");
        return;
      }
      showAlert("");
      this.map.goTo(site[0], site[1], SITE_RESOLUTION_M);
      this.locate({ site: `${site[0].toFixed(5)},${site[1].toFixed(5)}` });
    });
    byId("clear-site").addEventListener("click", () => this.locate({ site: null }));
    const ids = byId<HTMLInputElement>("product-id");
    ids.addEventListener("focus", () => {
      const list = byId<HTMLDataListElement>("product-ids");
      if (!list.childElementCount) list.replaceChildren(...this.map.properties.map((p) => h("option", { value: p.id })));
    });
    const find = byId<HTMLFormElement>("find-product");
    find.addEventListener("submit", (event) => {
      event.preventDefault();
      const text = byId<HTMLInputElement>("product-id").value.trim();
      const matches = text ? this.map.properties.filter((p) => p.id.toLowerCase().includes(text.toLowerCase())) : [];
      const exact = matches.find((p) => p.id === text);
      if (!matches.length) {
        showAlert(`no footprint on the map has an id containing "${text || "(empty)"}"`, "Find product");
        return;
      }
      showAlert("");
      if (exact || matches.length === 1) {
        const id = (exact ?? matches[0]).id;
        this.selectProduct(id);
        this.map.fit([id]);
        return;
      }
      this.map.fit(matches.map((p) => p.id));
      this.map.choose(matches.slice(0, MAX_CHOICES));
    });
  }

  /** Set or clear the region (bbox) or the site of the pair listing, from its first page. */
  private locate(changes: { bbox?: string | null; site?: string | null }): void {
    updateUrl({ ...changes, offset: null });
    this.showRegion();
    this.showSite();
    void this.loadPairs();
  }

  private applyBasemap(): void {
    const value = byId<HTMLSelectElement>("basemap").value;
    const kind: Basemap = value === "imagery" || value === "user" ? value : "";
    this.map.setBasemap(kind);
    updateUrl({ basemap: kind || null });
  }

  /** Offer the user's basemap when the server has one (OHRC_BASEMAP), and show it when
   * the URL asks for it; the list was requested before the page was built. */
  async loadUserBasemap(request: Promise<BasemapInfo[]>): Promise<void> {
    const [info] = await request;
    if (!info) return;
    this.map.addUserBasemap(userBasemapLayer(info));
    const select = byId<HTMLSelectElement>("basemap");
    select.append(h("option", { value: "user", title: info.url }, `${info.name} (${info.kind === "geotiff" ? "GeoTIFF" : "XYZ"})`));
    if (this.wantedBasemap === "user") {
      select.value = "user";
      this.applyBasemap();
    }
  }

  private automaticProjection(): MapProjectionName {
    return chooseProjection(this.centres);
  }

  /** Mean latitude of each footprint's corners, degrees. */
  private centres: number[] = [];

  /** Show the footprints (requested before the page was built), choose the projection and
   * view, colour them. */
  async loadFootprints(request: Promise<FootprintCollection>): Promise<void> {
    const collection = await request;
    this.centres = collection.features.map((f) => meanLatitude(f.geometry?.coordinates[0] ?? []));
    const params = urlParams();
    if (!isProjection(params.get("proj"))) this.map.setProjection(chooseProjection(this.centres));
    this.map.setFootprints(collection);
    this.applyColors();
    const view = (params.get("view") ?? "").split(",").map(Number);
    if (view.length === 3 && view.every(Number.isFinite)) this.map.setViewState({ lon: view[0], lat: view[1], resolution: view[2] });
    else this.map.fit();
    this.map.basemapTilesFirst();
    this.showRegion();
    this.showSite();
    byId("footprint-count").textContent = `${this.map.footprintCount} footprint(s)`;
    const selected = params.get("sel");
    if (selected) this.selectProduct(selected);
  }

  private applyColors(): void {
    const value = byId<HTMLSelectElement>("color-by").value;
    const coloring = colorFootprints(this.map.properties, isColor(value) ? value : "sun_elevation");
    this.map.setColors(coloring.colors);
    fill(byId("legend"), h("span", { class: "legend-title" }, coloring.title),
      ...coloring.legend.map((entry) => h("span", { class: "legend-entry" }, h("span", { class: "swatch", style: `background: ${entry.color}` }), entry.text)));
  }

  private showRegion(): void {
    const box = parseBox(urlParams().get("bbox"));
    this.map.showRegion(box);
    const region = byId("region-text");
    region.textContent = box ? `Region ${describeBox(box)}` : "No region: all of the Moon";
    region.title = box ? `bbox=${formatBox(box)} (lon_min,lat_min,lon_max,lat_max)` : "";
    byId<HTMLButtonElement>("clear-region").disabled = box === null;
  }

  private showSite(): void {
    const site = parseLonLat(urlParams().get("site") ?? "");
    this.map.showSite(site);
    byId("site-text").textContent = site ? `Pairs covering ${formatLongitude(site[0])}, ${formatLatitude(site[1])}` : "No site";
    byId<HTMLButtonElement>("clear-site").disabled = site === null;
    if (site) byId<HTMLInputElement>("site").value = `${site[0]}, ${site[1]}`;
  }

  private selectProduct(id: string | null): void {
    updateUrl({ sel: id });
    this.map.select(id);
    const panel = byId("product-panel");
    if (!id) {
      fill(panel, h("p", { class: "note" }, "Select a footprint on the map (or find a product by id) to see its details."));
      return;
    }
    void reporting(`Product ${id}`, async () => {
      fill(panel, productPanel(await api.product(id)));
    });
  }

  /** The page of pairs the URL's filters, sort and offset select (or the answer to that
   * query requested already). */
  async loadPairs(requested?: Promise<Page<Pair>>): Promise<void> {
    const params = urlParams();
    const request = ++this.pairsRequest;
    const query = pairQuery(params);
    const table = byId<HTMLTableElement>("pair-table");
    table.setAttribute("aria-busy", "true");
    try {
      const page = await (requested ?? requestPairs(params));
      if (request !== this.pairsRequest) return;
      showAlert("");
      renderPairTable(table, page, query.sort, numberParam(params, "pair"), {
        sort: (sort) => {
          updateUrl({ sort: sort === "-score" ? null : sort, offset: null });
          void this.loadPairs();
        },
        explain: (pair) => void this.explainPair(pair),
        page: (next) => {
          updateUrl({ offset: next || null });
          void this.loadPairs();
        },
      });
    } catch (error) {
      if (request !== this.pairsRequest) return;
      showAlert(error instanceof Error ? error.message : String(error), "Pairs");
      table.dataset.loaded = "0";
    } finally {
      table.removeAttribute("aria-busy");
    }
  }

  private async explainPair(pair: Pick<Pair, "id">): Promise<void> {
    updateUrl({ pair: pair.id });
    for (const row of document.querySelectorAll("#pair-table tr[data-pair]")) {
      row.classList.toggle("selected", row.getAttribute("data-pair") === String(pair.id));
    }
    await reporting(`Pair ${pair.id}`, async () => {
      const detail = await api.pair(pair.id);
      fill(byId("pair-panel"), pairPanel(detail));
      this.map.showPair(detail.left_id, detail.right_id, detail.common_footprint);
    });
  }

  async start(footprints: Promise<FootprintCollection>, pairs: Promise<Page<Pair>>, basemaps: Promise<BasemapInfo[]>): Promise<void> {
    const pairId = numberParam(urlParams(), "pair");
    // The basemap first (its list is small and soon here): the footprints are then drawn
    // once, with the fill they have over a basemap, in the frame that asks for the basemap's
    // tiles of their view.
    const basemap = reporting("Basemap", () => this.loadUserBasemap(basemaps));
    let drawn = this.map.complete();
    await Promise.all([
      reporting("Footprints", async () => {
        await basemap;
        await this.loadFootprints(footprints);
        drawn = this.map.complete(); // the frame drawing them and every tile of their view
      }),
      this.loadPairs(pairs),
    ]);
    this.trackView();
    if (pairId !== null) await this.explainPair({ id: pairId });
    await drawn;
    byId("map").dataset.footprints = String(this.map.footprintCount);
    document.body.dataset.readyMs = String(Math.round(performance.now()));
  }
}

/** The page of pairs of the URL's filters, sort and offset. */
function requestPairs(params: URLSearchParams): Promise<Page<Pair>> {
  return api.pairs({ ...pairQuery(params), limit: PAGE_SIZE, offset: numberParam(params, "offset") ?? 0 });
}

// The requests leave before the map is built, which takes a while.
const footprints = api.footprints();
const pairs = requestPairs(urlParams());
const basemaps = api.basemaps();
for (const request of [footprints, pairs, basemaps]) request.catch(() => undefined);
void new CatalogPage().start(footprints, pairs, basemaps);
