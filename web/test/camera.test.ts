// The product panel's camera rows: source, geolocation check, and the advice without one.
import { describe, expect, it } from "vitest";
import type { Camera, Product } from "../src/api/types";
import { cameraFacts, geolocationText } from "../src/catalog/camera";

const ADVICE = "to give it one, ingest it with SPICE kernels (`ohrc ingest PATH --kernels DIR`, ...)";

function camera(overrides: Partial<Camera>): Camera {
  return {
    source: "spice", isd_path: "/data/cameras/x_isd.json", model_name: "USGS_ASTRO_LINE_SCANNER_SENSOR_MODEL",
    sensor_name: "CH2_OHRC", sha256: null, status: "ok", report: { line_time_s: 1.621e-4 },
    geolocation_median_m: 12.34, geolocation_max_m: 40.06, geolocation_points: 121, ...overrides,
  };
}

function product(cam: Camera | null, advice: string | null): Product {
  return {
    id: "ch2_ohr_nrp_20251109T1108358871_d_img_d18", label_path: "/archive/x.xml", label_format: "pds4",
    processing_level: "raw", data_type: "UnsignedByte", offset_bytes: 0, file_name: "x.img", file_size: 10000,
    md5: null, line_time_s: 1.621e-4, detector_pixel_width_m: 5.2e-6, focal_length_m: 2.08,
    lon_min: null, lon_max: null, lat_min: null, lat_max: null, projection: null, area: null, job_id: null,
    image_path: "/archive/x.img",
    start_utc: "2025-11-09T11:08:35.887100Z", stop_utc: "2025-11-09T11:08:51.468900Z", lines: 100, samples: 100,
    orbit_number: null, altitude_m: null, pixel_resolution_m: null, roll_deg: null, pitch_deg: null, yaw_deg: null,
    sun_azimuth_deg: null, sun_elevation_deg: null, solar_incidence_deg: null, orbit_direction: null,
    footprint: null, corners_source: null, missing: [], image_status: "ok", ancillary: null,
    camera: cam, camera_advice: advice,
  };
}

describe("camera facts", () => {
  it("name a built camera's source and its geolocation check", () => {
    expect(cameraFacts(product(camera({}), null))).toEqual([
      ["Camera", "built from SPICE kernels"],
      ["Geolocation vs lattice", "median 12.3 m, max 40.1 m over 121 lattice points"],
    ]);
  });

  it("say when no lattice was there to check against", () => {
    const unchecked = camera({ source: "isd", geolocation_median_m: null, geolocation_max_m: null, geolocation_points: null });
    expect(geolocationText(unchecked)).toBe("not checked (no lattice)");
    expect(cameraFacts(product(unchecked, null))[0]).toEqual(["Camera", "ISD beside the label"]);
  });

  it("give why there is no camera and how to get one", () => {
    const none = camera({ source: "label", isd_path: null, status: "no camera file beside the label",
      report: null, geolocation_median_m: null, geolocation_max_m: null, geolocation_points: null });
    expect(cameraFacts(product(none, ADVICE))).toEqual([
      ["Camera", "none (label geometry only)"],
      ["Camera status", "no camera file beside the label"],
      ["How to get a camera", ADVICE],
    ]);
    expect(cameraFacts(product(null, ADVICE))).toEqual([["Camera", "none"], ["How to get a camera", ADVICE]]);
  });
});
