// What the product panel says about a product's camera: where it comes from, whether it is
// usable, its geolocation check against the download's lattice, and how to get one.
import type { Camera, CameraSource, Product } from "../api/types";
import { num } from "../ui/format";

const SOURCES: Record<CameraSource, string> = {
  isd: "ISD beside the label",
  spice: "built from SPICE kernels",
  oat: "built from the .oat orbit and attitude file",
  label: "none (label geometry only)",
};

/** The geolocation check: median and largest ground offset (m) over the lattice points. */
export function geolocationText(camera: Camera): string {
  if (camera.geolocation_points === null) return "not checked (no lattice)";
  return `median ${num(camera.geolocation_median_m, 1)} m, max ${num(camera.geolocation_max_m, 1)} m ` +
    `over ${camera.geolocation_points} lattice points`;
}

/** Panel rows about the camera: source, status, geolocation check, or how to get one. */
export function cameraFacts(product: Product): [string, string][] {
  const camera = product.camera;
  const rows: [string, string][] = [["Camera", camera ? SOURCES[camera.source] : "none"]];
  if (camera && camera.status !== "ok") rows.push(["Camera status", camera.status]);
  if (camera && camera.status === "ok") rows.push(["Geolocation vs lattice", geolocationText(camera)]);
  if (product.camera_advice) rows.push(["How to get a camera", product.camera_advice]);
  return rows;
}
