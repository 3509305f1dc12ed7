// One typed function per server endpoint the pages use.
import type { ParametersSchema } from "../pair/parameterFields";
import { queryString, request, send } from "./client";
import type {
  Schemas,
  Artifact,
  Estimate,
  EstimateRequest,
  FootprintCollection,
  Job,
  JobDetail,
  JobRequest,
  MosaicRequest,
  Overlap,
  Page,
  Pair,
  PairDetail,
  GroundGrid,
  PointHeight,
  Product,
  ReferenceDtm,
  Roi,
  TileInfo,
  WindowProposal,
  WindowTuple,
} from "./types";

type Query = Record<string, string | number | boolean | undefined | null>;

const enc = encodeURIComponent;

export const api = {
  footprints: () => request<FootprintCollection>("/api/footprints"),
  product: (id: string) => request<Product>(`/api/products/${enc(id)}`),
  pairs: (query: Query) => request<Page<Pair>>(`/api/pairs${queryString(query)}`),
  pair: (id: number) => request<PairDetail>(`/api/pairs/${id}`),
  tiles: (productId: string) => request<TileInfo>(`/api/products/${enc(productId)}/tiles`),
  basemaps: () => request<Schemas["BasemapOut"][]>("/api/footprints/basemaps"),
  proposeWindow: (pairId: number, leftWindow: WindowTuple) =>
    send<WindowProposal>(`/api/pairs/${pairId}/propose-window`, { left_window: leftWindow }),
  overlap: (pairId: number) => request<Overlap>(`/api/pairs/${pairId}/overlap`),
  rois: (pairId: number) => request<Roi[]>(`/api/pairs/${pairId}/rois`),
  saveRoi: (pairId: number, roi: Schemas["RoiIn"]) => send<Roi>(`/api/pairs/${pairId}/rois`, roi),
  deleteRoi: (pairId: number, roiId: number) =>
    request<null>(`/api/pairs/${pairId}/rois/${roiId}`, { method: "DELETE" }),
  estimate: (body: EstimateRequest) => send<Estimate>("/api/jobs/estimate", body),
  referenceDtms: () => request<ReferenceDtm[]>("/api/reference-dtms"),
  referenceHeight: (lon: number, lat: number) =>
    request<PointHeight>(`/api/reference-dtms/height${queryString({ lon, lat })}`),
  ground: (productId: string, x: number, y: number) =>
    request<PointHeight>(`/api/products/${enc(productId)}/ground${queryString({ x, y })}`),
  groundGrid: (productId: string, size: number) =>
    request<GroundGrid>(`/api/products/${enc(productId)}/ground-grid${queryString({ size })}`),
  submitJob: (body: JobRequest) => send<JobDetail>("/api/jobs", body),
  submitMosaic: (body: MosaicRequest) => send<JobDetail>("/api/mosaics", body),
  jobs: (query: Query) => request<Page<Job>>(`/api/jobs${queryString(query)}`),
  job: (id: string) => request<JobDetail>(`/api/jobs/${enc(id)}`),
  cancelJob: (id: string) => send<Job>(`/api/jobs/${enc(id)}/cancel`, {}),
  retryJob: (id: string) => send<Job>(`/api/jobs/${enc(id)}/retry`, {}),
  artifacts: (id: string) => request<Artifact[]>(`/api/jobs/${enc(id)}/artifacts`),
  jobTiles: (id: string) => request<Schemas["TiledStageOut"][]>(`/api/jobs/${enc(id)}/tiles`),
};

/** The last ``bytes`` of a job's log (an HTTP range request; the whole log when shorter). */
export async function jobLogTail(id: string, bytes = 16384): Promise<string> {
  const response = await fetch(`/api/jobs/${enc(id)}/log`, {
    headers: { Range: `bytes=-${bytes}` },
  });
  if (response.status === 416) return "";
  if (!response.ok) throw new Error(`log of job ${id}: HTTP ${response.status}`);
  const text = await response.text();
  if (response.status !== 206) return text.slice(-bytes);
  const fromStart = /^bytes 0-/.test(response.headers.get("Content-Range") ?? "");
  const firstBreak = text.indexOf("\n");
  return fromStart || firstBreak < 0 ? text : text.slice(firstBreak + 1);
}

/** One stage of the job pipeline, as GET /api/stages lists it, with its parameters. */
export type PipelineStage = Omit<Schemas["PipelineStageOut"], "parameters"> & { parameters: ParametersSchema };

/** The stages jobs run, in the order they run (GET /api/stages). */
export function pipelineStages(): Promise<PipelineStage[]> {
  return request<PipelineStage[]>("/api/stages");
}
