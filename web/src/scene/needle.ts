//! The instruments: the Tuohy needle (curved tip, 1 cm depth marks, wings and hub), the saline
//! loss-of-resistance syringe when fitted (its plunger moving while pressed), and the anaesthetic
//! syringe. Their tip sits at the sample's tip, their axis along its direction.

import {
  CylinderGeometry,
  BoxGeometry,
  ConeGeometry,
  Group,
  Mesh,
  MeshStandardMaterial,
  Quaternion,
  Vector3,
  type BufferGeometry,
  type Material,
} from "three";
import { SHAFT_MM } from "../anatomy";
import type { Frame, SceneLayer } from "./layer";

/** Drawn radius, mm: an 18G needle is 1.27 mm across; drawn a little thicker to be seen. */
const SHAFT_R = 0.85;
const FWD = new Vector3(0, 0, -1);
/** The syringe's bore: mL per mm of barrel (a 14.5 mm bore, assets/syringe/lor-syringe.toml). */
const BARREL_ML_PER_MM = (Math.PI * 0.25 * 14.5 * 14.5) / 1000;
/** Where the drawn barrel's contents begin, mm along the needle from its tip. */
const BARREL_NOZZLE_Z = SHAFT_MM + 22;

export class NeedleLayer implements SceneLayer {
  readonly object = new Group();
  private readonly tuohy = new Group();
  private readonly saline = new Group();
  private readonly plunger = new Group();
  private readonly anaesthetic = new Group();
  private readonly owned: Array<BufferGeometry | Material> = [];
  private readonly q = new Quaternion();
  private readonly v = new Vector3();
  private plungerTravel = 0;
  private plungerTarget = 0;
  private readonly fluidMesh: Mesh;
  private readonly salineMat: MeshStandardMaterial;
  private readonly airMat: MeshStandardMaterial;

  constructor() {
    const steel = this.own(new MeshStandardMaterial({ color: 0xc9d1d9, metalness: 0.85, roughness: 0.25 }));
    const mark = this.own(new MeshStandardMaterial({ color: 0x1b1f24, metalness: 0.3, roughness: 0.6 }));
    const hubMat = this.own(new MeshStandardMaterial({ color: 0x3aa0ff, roughness: 0.4, transparent: true, opacity: 0.85 }));
    const glass = this.own(new MeshStandardMaterial({ color: 0xeaf6ff, roughness: 0.1, transparent: true, opacity: 0.3, depthWrite: false }));
    const rubber = this.own(new MeshStandardMaterial({ color: 0x30363d, roughness: 0.8 }));
    const white = this.own(new MeshStandardMaterial({ color: 0xf4f4f4, roughness: 0.5 }));
    const saline = this.own(new MeshStandardMaterial({ color: 0xa8dcff, transparent: true, opacity: 0.45, depthWrite: false }));
    const air = this.own(new MeshStandardMaterial({ color: 0xf2f5f8, transparent: true, opacity: 0.18, depthWrite: false }));
    this.salineMat = saline;
    this.airMat = air;

    // Local frame: tip at the origin, the shaft along +z (towards the hub); the needle points -z.
    const shaft = this.own(new CylinderGeometry(SHAFT_R, SHAFT_R, SHAFT_MM, 12));
    shaft.rotateX(Math.PI / 2);
    shaft.translate(0, 0, SHAFT_MM / 2 + 2.5);
    this.tuohy.add(new Mesh(shaft, steel));
    // The Tuohy's Huber tip: the last 3 mm bent about 20 degrees.
    const tip = this.own(new CylinderGeometry(SHAFT_R * 0.8, SHAFT_R, 3, 12));
    tip.rotateX(Math.PI / 2);
    const tipMesh = new Mesh(tip, steel);
    tipMesh.position.set(0, 0.5, 1.3);
    tipMesh.rotation.x = 0.35;
    this.tuohy.add(tipMesh);
    // 1 cm marks.
    const ring = this.own(new CylinderGeometry(SHAFT_R * 1.12, SHAFT_R * 1.12, 0.9, 12));
    ring.rotateX(Math.PI / 2);
    for (let d = 10; d < SHAFT_MM; d += 10) {
      const m = new Mesh(ring, mark);
      m.position.z = d;
      this.tuohy.add(m);
    }
    // Hub and wings.
    const hub = this.own(new CylinderGeometry(3.2, 2.2, 16, 16));
    hub.rotateX(Math.PI / 2);
    const hubMesh = new Mesh(hub, hubMat);
    hubMesh.position.z = SHAFT_MM + 10;
    this.tuohy.add(hubMesh);
    const wings = this.own(new BoxGeometry(26, 1.4, 8));
    const wingMesh = new Mesh(wings, hubMat);
    wingMesh.position.z = SHAFT_MM + 5;
    this.tuohy.add(wingMesh);
    this.tuohy.name = "Tuohy needle";
    this.saline.name = "loss-of-resistance syringe";
    this.plunger.name = "plunger";
    this.anaesthetic.name = "anaesthetic syringe";
    this.object.add(this.tuohy);

    // The saline syringe on the hub: barrel, fluid, plunger.
    const barrel = this.own(new CylinderGeometry(8, 8, 62, 24, 1, true));
    barrel.rotateX(Math.PI / 2);
    const barrelMesh = new Mesh(barrel, glass);
    barrelMesh.position.z = SHAFT_MM + 50;
    // A unit-long column, stretched to the contents' length each frame.
    const fluid = this.own(new CylinderGeometry(7.4, 7.4, 1, 20));
    fluid.rotateX(Math.PI / 2);
    const fluidMesh = new Mesh(fluid, saline);
    fluidMesh.scale.z = 40;
    fluidMesh.position.z = SHAFT_MM + 42;
    this.fluidMesh = fluidMesh;
    this.saline.add(barrelMesh, fluidMesh);
    const stopper = this.own(new CylinderGeometry(7.6, 7.6, 4, 20));
    stopper.rotateX(Math.PI / 2);
    const rod = this.own(new CylinderGeometry(1.8, 1.8, 56, 8));
    rod.rotateX(Math.PI / 2);
    const thumb = this.own(new CylinderGeometry(10, 10, 2, 24));
    thumb.rotateX(Math.PI / 2);
    const st = new Mesh(stopper, rubber);
    st.position.z = 0;
    const rd = new Mesh(rod, white);
    rd.position.z = 29;
    const th = new Mesh(thumb, white);
    th.position.z = 57;
    this.plunger.add(st, rd, th);
    this.plunger.position.z = SHAFT_MM + 64;
    this.saline.add(this.plunger);
    this.object.add(this.saline);

    // The anaesthetic syringe: a fine short needle on a small syringe.
    const fine = this.own(new CylinderGeometry(0.35, 0.35, 38, 8));
    fine.rotateX(Math.PI / 2);
    fine.translate(0, 0, 19);
    const small = this.own(new CylinderGeometry(5, 5, 50, 20, 1, true));
    small.rotateX(Math.PI / 2);
    const smallMesh = new Mesh(small, glass);
    smallMesh.position.z = 38 + 27;
    const cone = this.own(new ConeGeometry(5, 4, 20));
    cone.rotateX(-Math.PI / 2);
    const coneMesh = new Mesh(cone, white);
    coneMesh.position.z = 40;
    this.anaesthetic.add(new Mesh(fine, steel), smallMesh, coneMesh);
    this.object.add(this.anaesthetic);
  }

  private own<T extends BufferGeometry | Material>(x: T): T {
    this.owned.push(x);
    return x;
  }

  update(f: Frame): void {
    const s = f.sample;
    this.object.visible = !!s;
    if (!s) return;
    this.object.position.set(s.tip_mm[0], s.tip_mm[1], s.tip_mm[2]);
    this.q.setFromUnitVectors(FWD, this.v.set(s.direction[0], s.direction[1], s.direction[2]).normalize());
    this.object.quaternion.copy(this.q);
    // The Tuohy stays in hand while the catheter is threaded through it, until it is removed; a
    // swab or the fingers show no instrument.
    const out = f.trainer?.needleRemoved ?? false;
    const tuohy = (s.tool === "tuohy" || s.tool === "catheter") && !out;
    this.tuohy.visible = tuohy;
    this.anaesthetic.visible = s.tool === "anaesthetic_syringe";
    this.saline.visible = tuohy && s.syringe_fitted;
    const y = s.syringe;
    if (y) {
      // The physical syringe: the contents fill the barrel from its nozzle to the stopper, as
      // long as their volume over the bore (the drawn barrel is the real one's size).
      const len = Math.max(0.2, y.barrel_ml / BARREL_ML_PER_MM);
      this.fluidMesh.scale.z = len;
      this.fluidMesh.position.z = BARREL_NOZZLE_Z + len / 2;
      this.fluidMesh.material = y.contents === "air" ? this.airMat : this.salineMat;
      this.plunger.position.z = BARREL_NOZZLE_Z + len + 2;
      this.plungerTravel = this.plungerTarget = 0;
      return;
    }
    // A recording made before the physical syringe: the plunger goes in a little against
    // resistance, freely where resistance is lost.
    this.fluidMesh.scale.z = 40;
    this.fluidMesh.position.z = SHAFT_MM + 42;
    this.fluidMesh.material = this.salineMat;
    const target = s.plunger_pressed ? (s.pressure_kpa !== null && s.pressure_kpa < 12 ? 14 : 3) : 0;
    this.plungerTarget = target;
    this.plungerTravel += (target - this.plungerTravel) * 0.15;
    if (Math.abs(target - this.plungerTravel) < 0.02) this.plungerTravel = target;
    this.plunger.position.z = SHAFT_MM + 64 - this.plungerTravel;
  }

  /** What the drawn syringe shows: its contents' length in the barrel (mm), the stopper's place along the needle from the tip (mm), and whether it holds air. */
  syringeDrawn(): { visible: boolean; contents_mm: number; stopper_z_mm: number; air: boolean } {
    return { visible: this.saline.visible, contents_mm: this.fluidMesh.scale.z, stopper_z_mm: this.plunger.position.z, air: this.fluidMesh.material === this.airMat };
  }

  animating(): boolean {
    return this.object.visible && this.plungerTravel !== this.plungerTarget;
  }

  dispose(): void {
    for (const o of this.owned) o.dispose();
  }
}
