// The cursor readout's requests: asked once the pointer rests, one in flight, only the
// latest waiting point asked next, never a stale answer shown; and its height text.
import { afterEach, beforeEach, describe, expect, it, vi } from "vitest";
import { heightText, REST_MS, RestingRequests } from "../src/geo/readout";

/** RestingRequests over a fake server whose answers the test releases one by one. */
function fakeServer() {
  const asked: number[] = [];
  const pending: (() => void)[] = [];
  const answered: [number, number | Error][] = [];
  const requests = new RestingRequests<number, number>(
    (point) => {
      asked.push(point);
      return new Promise((resolve) => pending.push(() => resolve(point * 10)));
    },
    (point, result) => answered.push([point, result]),
  );
  const release = async () => {
    pending.shift()?.();
    await vi.advanceTimersByTimeAsync(0);
  };
  return { requests, asked, answered, release };
}

describe("resting requests", () => {
  beforeEach(() => {
    vi.useFakeTimers();
  });
  afterEach(() => {
    vi.useRealTimers();
  });

  it("ask nothing while the pointer moves, then the point it rests on", async () => {
    const server = fakeServer();
    for (let point = 1; point <= 5; point += 1) {
      server.requests.move(point);
      await vi.advanceTimersByTimeAsync(REST_MS / 2);
    }
    expect(server.asked).toEqual([]);
    await vi.advanceTimersByTimeAsync(REST_MS);
    expect(server.asked).toEqual([5]);
    await server.release();
    expect(server.answered).toEqual([[5, 50]]);
  });

  it("keep one request in flight and ask only the latest point next", async () => {
    const server = fakeServer();
    server.requests.move(1);
    await vi.advanceTimersByTimeAsync(REST_MS);
    for (const point of [2, 3, 4]) {
      server.requests.move(point);
      await vi.advanceTimersByTimeAsync(REST_MS);
    }
    expect(server.asked).toEqual([1]);
    await server.release();
    expect(server.asked).toEqual([1, 4]);
    expect(server.answered).toEqual([]);  // the pointer had left point 1
    await server.release();
    expect(server.answered).toEqual([[4, 40]]);
  });

  it("drop the answer in flight when the pointer leaves", async () => {
    const server = fakeServer();
    server.requests.move(7);
    await vi.advanceTimersByTimeAsync(REST_MS);
    server.requests.cancel();
    await server.release();
    await vi.advanceTimersByTimeAsync(REST_MS);
    expect(server.asked).toEqual([7]);
    expect(server.answered).toEqual([]);
  });
});

describe("height text", () => {
  const point = { lon: 25, lat: -13, height_m: -1502.3456, source: "nac.tif", source_id: "dtm:1" };

  it("gives metres to the centimetre and the raster's name", () => {
    expect(heightText(point, "height", "none")).toBe("height -1502.35 m (nac.tif)");
    expect(heightText(point, "DEM", "none", false)).toBe("DEM -1502.35 m");
    expect(heightText({ ...point, height_m: null, source: null }, "height", "no NAC DTM here")).toBe("no NAC DTM here");
  });
});
