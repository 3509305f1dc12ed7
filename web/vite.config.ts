// Vite build of the pages (catalog, pair, jobs, review, mosaic) into dist/, served by the app at /.
// `npm run dev` proxies /api to a server started with `ohrc serve` on port 8000.
import { resolve } from "node:path";
import { defineConfig } from "vitest/config";

const here = import.meta.dirname;

export default defineConfig({
  build: {
    outDir: "dist",
    emptyOutDir: true,
    chunkSizeWarningLimit: 1024,
    rollupOptions: {
      input: {
        catalog: resolve(here, "index.html"),
        pair: resolve(here, "pair.html"),
        jobs: resolve(here, "jobs.html"),
        review: resolve(here, "review.html"),
        mosaic: resolve(here, "mosaic.html"),
      },
    },
  },
  server: { proxy: { "/api": "http://127.0.0.1:8000" } },
  test: {
    include: ["src/**/*.test.ts", "test/**/*.test.ts"],
    environment: "node",
  },
});
