// Types of the server's JSON answers, generated from its OpenAPI document (schema.d.ts, made
// at build time by `npm run generate` from openapi.json, which scripts/openapi.py writes):
// one source for the API's types. Angles in degrees, longitudes 0..360 east, lengths in
// metres, times UTC (ISO 8601 strings), windows <x, y, width, height> in full-image pixels.
// Only what the server sends outside its schemas (GeoJSON geometry) is typed here.
import type { components } from "./schema";

export type Schemas = components["schemas"];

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

export type Camera = Schemas["CameraOut"];
export type CameraSource = Camera["source"];
export type Product = Omit<Schemas["ProductOut"], "footprint"> & { footprint: GeoJsonPolygon | null };
export type Pair = Schemas["PairOut"];
export type ScoreTerm = Schemas["ScoreTermOut"];
export type PairDetail = Omit<Schemas["PairDetailOut"], "common_footprint"> & { common_footprint: GeoJsonPolygon | null };
export type TileInfo = Schemas["TileInfoOut"];
export type WindowProposal = Omit<Schemas["ProposeWindowOut"], "right_window" | "projected_window"> & {
  right_window: WindowTuple; projected_window: WindowTuple };
export type Overlap = Schemas["OverlapOut"];
export type Roi = Omit<Schemas["RoiOut"], "left_window" | "right_window"> & {
  left_window: WindowTuple; right_window: WindowTuple | null };
export type Estimate = Schemas["EstimateOut"];
export type ReferenceDtm = Schemas["ReferenceDtmOut"];
/** A ground point (degrees) and the height there (m above the 1737.4 km sphere). */
export type PointHeight = Schemas["PointHeightOut"];
export type GroundGrid = Schemas["GroundGridOut"];
export type Job = Schemas["JobOut"];
export type JobState = Job["state"];
export type JobKind = Job["kind"];
export type JobStage = Schemas["StageOut"];
export type StageState = JobStage["state"];
export type JobDetail = Schemas["JobDetail"];
export type Artifact = Schemas["ArtifactOut"];
/** POST /api/jobs body. */
export type JobRequest = Schemas["JobRequest"];
export type EstimateRequest = Schemas["EstimateIn"];
/** POST /api/mosaics body. */
export type MosaicRequest = Schemas["MosaicRequest"];
