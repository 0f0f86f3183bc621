//! Stands in for `Bone`, `BoneShape` and `BonePiece`, which the generated `protocol.ts` uses (in
//! `Anatomy.bones`) but does not define: the generator does not export them yet. They are copied
//! from `shared-schema/server-message.schema.json` (the Rust types in
//! `gateway/crates/trainer/src/anatomy.rs`). Code names them through `Anatomy["bones"][number]`,
//! so deleting this file, once the generator emits the types, changes nothing else.

/** What bone a point is in (a spinous process carries its index into `spinous_processes`). */
type Bone = { spinous_process: number } | "lamina" | "articular_process" | "transverse_process" | "pedicle" | "vertebral_body" | "sacrum";

/** A piece of bone's shape, patient frame, mm. */
type BoneShape =
  | {
      kind: "box";
      centre_mm: [number, number, number];
      /** Its local x, y and z axes in the patient frame (unit vectors). */
      axes: [[number, number, number], [number, number, number], [number, number, number]];
      half_extents_mm: [number, number, number];
    }
  | { kind: "capsule"; a_mm: [number, number, number]; b_mm: [number, number, number]; radius_mm: number };

/** A piece of the spine's bone, as the model feels it and the browser draws it. */
type BonePiece = { bone: Bone; vertebra: string; shape: BoneShape };
