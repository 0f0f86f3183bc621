//! Procedural tissue textures (section 6.2: each layer its own look), made once per layer from a
//! seeded pattern: no image files, nothing to license. The owner (TissueLayer) disposes them.

import { DataTexture, RGBAFormat, RepeatWrapping, SRGBColorSpace, LinearFilter, LinearMipmapLinearFilter } from "three";

/** A small deterministic random number generator (mulberry32). */
export function rng(seed: number): () => number {
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

type Pattern = (u: number, v: number, r: () => number, cells: Array<[number, number]>) => number;

const cellular: Pattern = (u, v, _r, cells) => {
  // Distance to the nearest of a few points, wrapped: fat lobules, cells.
  let best = 9;
  for (const [cx, cy] of cells) {
    const dx = Math.min(Math.abs(u - cx), 1 - Math.abs(u - cx));
    const dy = Math.min(Math.abs(v - cy), 1 - Math.abs(v - cy));
    best = Math.min(best, Math.hypot(dx, dy));
  }
  return Math.min(1, best * 6);
};
const fibres: Pattern = (u, v) => 0.5 + 0.5 * Math.sin(v * Math.PI * 2 * 14 + Math.sin(u * Math.PI * 2 * 3) * 1.5);
const pores: Pattern = (_u, _v, r) => (r() < 0.04 ? 0 : 0.85 + r() * 0.15);
const smooth: Pattern = (u, v) => 0.8 + 0.2 * Math.sin(u * Math.PI * 4) * Math.sin(v * Math.PI * 4);

const PATTERNS: Record<string, Pattern> = {
  skin: pores,
  fat: cellular,
  supraspinous_ligament: fibres,
  interspinous_ligament: fibres,
  ligamentum_flavum: fibres,
  epidural_space: cellular,
  dura_mater: smooth,
  cerebrospinal_fluid: smooth,
  spinal_cord: fibres,
  bone: pores,
};

/** A 64x64 texture for a layer: its colour modulated by its pattern. */
export function tissueTexture(name: string, color: number, seed = 7): DataTexture {
  const n = 64;
  const data = new Uint8Array(n * n * 4);
  const r = rng(seed + name.length * 131);
  const cells: Array<[number, number]> = Array.from({ length: 14 }, () => [r(), r()]);
  const pattern = PATTERNS[name] ?? smooth;
  const cr = (color >> 16) & 255;
  const cg = (color >> 8) & 255;
  const cb = color & 255;
  for (let y = 0; y < n; y++) {
    for (let x = 0; x < n; x++) {
      const k = 0.72 + 0.28 * pattern(x / n, y / n, r, cells);
      const i = (y * n + x) * 4;
      data[i] = Math.min(255, cr * k);
      data[i + 1] = Math.min(255, cg * k);
      data[i + 2] = Math.min(255, cb * k);
      data[i + 3] = 255;
    }
  }
  const t = new DataTexture(data, n, n, RGBAFormat);
  t.wrapS = t.wrapT = RepeatWrapping;
  t.colorSpace = SRGBColorSpace;
  t.magFilter = LinearFilter;
  t.minFilter = LinearMipmapLinearFilter;
  t.generateMipmaps = true;
  t.needsUpdate = true;
  return t;
}
