//! Where the patient sits in the world and where each camera preset looks from: pure math, shared
//! by the page (which owns the camera and its orbit) and the renderer (which may run in a worker).

import { Group, Plane, Vector3 } from "three";

export type CameraPreset = "trainee" | "lateral" | "section";
export type Posture = "sitting" | "lateral";

/** The posture's rotation of the patient frame (Euler XYZ, radians). */
export function postureEuler(p: Posture): [number, number, number] {
  return p === "sitting" ? [-0.3, 0, 0] : [0, 0, Math.PI / 2];
}

/** Patient frame to world: x mirrored (the patient frame is left-handed), then the posture. */
export function patientFrame(p: Posture): { posture: Group; frame: Group } {
  const posture = new Group();
  const frame = new Group();
  frame.scale.set(-1, 1, 1);
  posture.add(frame);
  posture.rotation.set(...postureEuler(p));
  posture.updateMatrixWorld(true);
  return { posture, frame };
}

/** A camera preset's eye and target in the world, and the section's cut (null for the others). */
export interface PresetPose {
  eye: Vector3;
  target: Vector3;
  cut: Plane | null;
}

export function presetPose(posture: Posture, preset: CameraPreset): PresetPose {
  const { frame } = patientFrame(posture);
  const world = (x: number, y: number, z: number) => frame.localToWorld(new Vector3(x, y, z));
  const target = world(0, 8, -30);
  if (preset === "trainee") return { eye: world(-80, 120, 310), target, cut: null };
  if (preset === "lateral") return { eye: world(-620, 20, -30), target, cut: null };
  // The sagittal cut: the patient's right half clipped away, seen from that side.
  const n = world(-1, 0, 0).sub(world(0, 0, 0)).normalize();
  const cut = new Plane().setFromNormalAndCoplanarPoint(n.negate(), world(0.5, 0, 0));
  return { eye: world(-560, 10, -35), target, cut };
}
