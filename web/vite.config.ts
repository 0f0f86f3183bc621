import { defineConfig } from "vitest/config";
import { fileURLToPath } from "node:url";

// The app is served by `tuohy serve` from web/dist; `npm run dev` proxies the API to a running
// server (TUOHY_URL, default http://127.0.0.1:8080) so the page and the socket share an origin.
const target = process.env.TUOHY_URL ?? "http://127.0.0.1:8080";

export default defineConfig({
  // Absolute asset URLs: the app is also served at nested paths (/review/sessions/7).
  base: "/",
  // The recording decoder's and the 3D renderer's workers share modules with the page: ES module workers.
  worker: { format: "es" },
  build: { outDir: "dist", emptyOutDir: true, target: "es2022", chunkSizeWarningLimit: 900 },
  server: {
    fs: { allow: [fileURLToPath(new URL("..", import.meta.url))] },
    proxy: { "/api": { target, ws: true, changeOrigin: false } },
  },
  test: { include: ["test/**/*.test.ts"], environment: "node" },
});
