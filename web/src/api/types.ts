// Types of the server's JSON answers (server/api/schemas.py, server/jobs/schemas.py and the tile,
// footprint, ROI and estimate endpoints). Angles in degrees, longitudes 0..360 east, lengths
// in metres, times UTC (ISO 8601 strings), windows <x, y, width, height> in full-image pixels.

/** A crop window: x (samples) and y (lines) of its top-left pixel edge, width, height. */
export type WindowTuple = [number, number, number, number];

export interface Page<T> {
  total: number;
  limit: number;
  offset: number;
  items: T[];
}

export interface GeoJsonPolygon {
  type: "Polygon";
  coordinates: number[][][];
}

export interface FootprintProperties {
  id: string;
  processing_level: string;
  start_utc: string;
  sun_elevation_deg: number | null;
  sun_azimuth_deg: number | null;
  pixel_resolution_m: number | null;
  orbit_number: number | null;
}

export interface FootprintFeature {
  type: "Feature";
  geometry: GeoJsonPolygon | null;
  properties: FootprintProperties;
}

export interface FootprintCollection {
  type: "FeatureCollection";
  features: FootprintFeature[];
}

/** Where a camera comes from: an ISD beside the label, built at ingest from SPICE kernels
 * or the product's .oat file, or none ("label": only the label's geometry). */
export type CameraSource = "isd" | "spice" | "oat" | "label";

export interface Camera {
  source: CameraSource;
  /** The ISD file; null for a "label" camera. */
  isd_path: string | null;
  model_name: string | null;
  sensor_name: string | null;
  /** "ok", "invalid: <reason>", or why there is none. */
  status: string;
  /** How a built camera was made (line times in s, kernels or OAT convention, misfit in m). */
  report: Record<string, unknown> | null;
  /** Ground offsets (m) from the download's longitude/latitude lattice; null without one. */
  geolocation_median_m: number | null;
  geolocation_max_m: number | null;
  geolocation_points: number | null;
}

export interface Product {
  id: string;
  label_path: string;
  processing_level: string;
  start_utc: string;
  stop_utc: string;
  lines: number;
  samples: number;
  orbit_number: number | null;
  altitude_m: number | null;
  pixel_resolution_m: number | null;
  roll_deg: number | null;
  pitch_deg: number | null;
  yaw_deg: number | null;
  sun_azimuth_deg: number | null;
  sun_elevation_deg: number | null;
  solar_incidence_deg: number | null;
  orbit_direction: string | null;
  footprint: GeoJsonPolygon | null;
  corners_source: string | null;
  missing: string[];
  image_status: string;
  /** The download's files of the product by kind: oat, oath, grid, browse. */
  ancillary: Record<string, string> | null;
  camera: Camera | null;
  /** How to give the product a usable camera; null when it has one. */
  camera_advice: string | null;
}

/** The pair figures of pipeline.pairs.PairFigures and the verdict under the criteria. */
export interface Pair {
  id: number;
  score: number;
  candidate: boolean;
  recommended: boolean;
  flags: string[];
  left_id: string;
  right_id: string;
  geometry_source: string;
  centroid_lon: number;
  centroid_lat: number;
  overlap_fraction: number;
  overlap_area_m2: number;
  baseline_m: number;
  height_m: number;
  b_over_h: number;
  convergence_deg: number;
  convergence_approx_deg: number;
  expected_precision_m: number;
  b_over_h_error: number | null;
  convergence_error_deg: number | null;
  incidence_diff_deg: number | null;
  sun_azimuth_diff_deg: number | null;
  sun_elevation_min_deg: number | null;
  time_gap_hours: number;
  orbit_gap: number;
  gsd1_m: number;
  gsd2_m: number;
  gsd_ratio: number;
  dem_posting_m: number;
}

export interface ScoreTerm {
  name: string;
  value: number;
  weight: number;
  contribution: number;
  reason: string;
}

export interface PairDetail extends Pair {
  terms: ScoreTerm[];
  rejections: string[];
  common_footprint: GeoJsonPolygon | null;
}

export interface TileInfo {
  width: number;
  height: number;
  tile_size: number;
  max_zoom: number;
  /** Image pixels per screen pixel at zoom 0..max_zoom (2**max_zoom down to 1). */
  resolutions: number[];
  url: string;
  stretch: { low: number; high: number };
}

export interface WindowProposal {
  right_window: WindowTuple;
  projected_window: WindowTuple;
  score: number | null;
  method: string;
}

export interface Overlap {
  left: [number, number][];
  right: [number, number][];
}

export interface Roi {
  id: number;
  name: string;
  left_window: WindowTuple;
  right_window: WindowTuple | null;
}

export interface Estimate {
  seconds: number;
  output_bytes: number;
  dem_size: [number, number];
  points: number;
}

export interface ReferenceDtm {
  id: number;
  path: string;
  resolution_x: number;
  width: number;
  height: number;
  nodata_fraction: number;
}

export type JobState = "queued" | "running" | "succeeded" | "failed" | "cancelled";

/** What a job runs: the stereo chain over a pair, or a mosaic of DEMs (POST /api/mosaics). */
export type JobKind = "stereo" | "mosaic";

export interface Job {
  id: string;
  kind: JobKind;
  /** The name given to a mosaic job; null for a stereo job. */
  name: string | null;
  state: JobState;
  /** The pair's products; null for a mosaic job. */
  left_id: string | null;
  right_id: string | null;
  pair_id: number | null;
  selection: string | null;
  stage: string | null;
  progress: number;
  stage_progress: Record<string, number>;
  attempts: number;
  cancel_requested: boolean;
  error_stage: string | null;
  error_message: string | null;
  dask_dashboard: string | null;
  created_at: string;
  started_at: string | null;
  finished_at: string | null;
}

export type StageState = "done" | "running" | "failed" | "pending" | "not selected";

export interface JobStage {
  name: string;
  folder: string;
  state: StageState;
  fraction: number;
  seconds: number | null;
  finished: string | null;
  parameters: Record<string, unknown> | null;
  figures: Record<string, unknown> | null;
}

export interface JobDetail extends Job {
  spec: Record<string, unknown>;
  stages: JobStage[];
}

export interface Artifact {
  path: string;
  size: number;
  modified: string;
  url: string;
}

/** POST /api/jobs body. */
export interface JobRequest {
  pair_id: number;
  left_window: WindowTuple;
  right_window?: WindowTuple;
  parameters: Record<string, unknown>;
  reference_dtm?: number;
  stages?: string;
}

export interface EstimateRequest {
  pair_id: number;
  left_window: WindowTuple;
  right_window?: WindowTuple;
  posting_m?: number;
  matcher?: string;
}

/** POST /api/mosaics body: DEM ids of GET /api/dems, highest priority first, over an optional
 * reference DTM (dtm:<id>); the blending length in cells, the posting in metres. */
export interface MosaicRequest {
  name: string;
  dems: string[];
  reference_dtm?: string;
  blend_px: number;
  posting_m?: number;
}
