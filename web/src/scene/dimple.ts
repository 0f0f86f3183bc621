//! The skin dimple before puncture: the displacement model of the thesis's section 4.5,
//!   eq. (22)  M_d = Z_tip / (N_cd^2 + 1)
//!   eq. (23)  N_d = M_d / S_t
//! where Z_tip is how far the tip has pressed the skin in (the depth while the skin is not yet
//! punctured), N_cd a vertex's distance from the contact point (in units of `spread_mm`: the
//! thesis counts mesh nodes, we count millimetres so the shape does not depend on the mesh), and
//! S_t the skin's stiffness property (table 18, 0..1). Our choice, written down: N_d is capped at
//! Z_tip, so no vertex goes deeper than the tip that pushes it (eq. 23 alone would push the
//! contact node 1/S_t times deeper than the tip). Each vertex moves along the needle's direction.
//! It runs in the vertex shader (`injectDimple`), so it costs nothing on the CPU; `dimpleMm` is
//! the same formula in TypeScript, for the tests and the cross-section.

import type { Material, WebGLProgramParametersWithUniforms } from "three";
import { Vector3 } from "three";

/** How far (mm) a vertex at `distance_mm` from the contact point moves, by eqs. (22)-(23). */
export function dimpleMm(press_mm: number, distance_mm: number, stiffness: number, spread_mm: number): number {
  if (!(press_mm > 0) || !(stiffness > 0) || !(spread_mm > 0)) return 0;
  const ncd = distance_mm / spread_mm;
  const md = press_mm / (ncd * ncd + 1);
  return Math.min(press_mm, md / stiffness);
}

/** The shader's inputs; change `.value`s per frame. */
export interface DimpleUniforms {
  uDimpleContact: { value: Vector3 };
  uDimpleDir: { value: Vector3 };
  uDimplePress: { value: number };
  uDimpleStiffness: { value: number };
  uDimpleSpread: { value: number };
}

export function dimpleUniforms(): DimpleUniforms {
  return {
    uDimpleContact: { value: new Vector3() },
    uDimpleDir: { value: new Vector3(0, 0, -1) },
    uDimplePress: { value: 0 },
    uDimpleStiffness: { value: 0.8 },
    uDimpleSpread: { value: 4 },
  };
}

const DECLS = /* glsl */ `
uniform vec3 uDimpleContact;
uniform vec3 uDimpleDir;
uniform float uDimplePress;
uniform float uDimpleStiffness;
uniform float uDimpleSpread;
float dimpleAt(vec3 p) {
  if (uDimplePress <= 0.0) return 0.0;
  float ncd = length(p - uDimpleContact) / uDimpleSpread;
  float md = uDimplePress / (ncd * ncd + 1.0);          // eq. (22)
  return min(uDimplePress, md / uDimpleStiffness);      // eq. (23), capped at the tip
}
`;

/** Adds the dimple to a built-in material's vertex shader (position and normal). */
export function injectDimple(material: Material, uniforms: DimpleUniforms): void {
  material.onBeforeCompile = (shader: WebGLProgramParametersWithUniforms) => {
    Object.assign(shader.uniforms, uniforms);
    shader.vertexShader = shader.vertexShader
      .replace("#include <common>", `#include <common>\n${DECLS}`)
      .replace(
        "#include <beginnormal_vertex>",
        /* glsl */ `#include <beginnormal_vertex>
        {
          // The slope of the dimple tilts the normal: finite differences along two tangents.
          float e = 0.35;
          vec3 t1 = normalize(cross(objectNormal, abs(objectNormal.y) < 0.9 ? vec3(0.0, 1.0, 0.0) : vec3(1.0, 0.0, 0.0)));
          vec3 t2 = cross(objectNormal, t1);
          float h0 = dimpleAt(position);
          if (h0 > 0.0005) {
            vec3 a = t1 * e + uDimpleDir * (dimpleAt(position + t1 * e) - h0);
            vec3 b = t2 * e + uDimpleDir * (dimpleAt(position + t2 * e) - h0);
            vec3 n = normalize(cross(a, b));
            objectNormal = dot(n, objectNormal) < 0.0 ? -n : n;
          }
        }`,
      )
      .replace("#include <begin_vertex>", "#include <begin_vertex>\ntransformed += uDimpleDir * dimpleAt(position);");
  };
  material.customProgramCacheKey = () => "dimple";
}
