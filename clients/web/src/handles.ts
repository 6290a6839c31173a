// Handles on the affordance: the axis (translate its point, rotate its direction: 5 degrees
// of freedom) and the grasp (translate the point, rotate the force). Dragging updates the
// drawing live; letting go sends adjust_axis or adjust_grasp.
import * as THREE from "three";
import { TransformControls } from "three/examples/jsm/controls/TransformControls.js";
import type { SceneView } from "./scene";
import type { Aff } from "./overlays";

export type HandleMode = "translate" | "rotate";
export type HandleKind = "axis" | "grasp";

const Z = new THREE.Vector3(0, 0, 1);
const X = new THREE.Vector3(1, 0, 0);

export class Handles {
  readonly axisObject = new THREE.Object3D();
  readonly graspObject = new THREE.Object3D();
  private axisCtl: TransformControls;
  private graspCtl: TransformControls;
  mode: HandleMode = "translate";
  /** The handle being dragged, if any. */
  dragging: HandleKind | null = null;
  private base: Aff | null = null;
  /** While dragging: the affordance as the handles say. */
  onDrag: (a: Aff) => void = () => {};
  /** Let go: the new axis or grasp. */
  onRelease: (kind: HandleKind, a: Aff) => void = () => {};
  private attached = false;

  constructor(private readonly view: SceneView) {
    this.axisObject.name = "axis handle";
    this.graspObject.name = "grasp handle";
    view.scene.add(this.axisObject, this.graspObject);
    this.axisCtl = this.control("axis", 0.65);
    this.graspCtl = this.control("grasp", 0.5);
    this.setMode("translate");
    // The gizmos' picking uses their matrices from the last render; renders are sparse on a
    // slow machine, so bring them up to date before the controls look at a pointer event.
    const sync = () => this.sync();
    view.canvas.parentElement?.addEventListener("pointerdown", sync, { capture: true });
    view.canvas.parentElement?.addEventListener("pointermove", sync, { capture: true });
  }

  private helpers: THREE.Object3D[] = [];

  private sync(): void {
    if (!this.attached) return;
    for (const h of this.helpers) h.updateMatrixWorld(true);
  }

  private control(kind: HandleKind, size: number): TransformControls {
    const c = new TransformControls(this.view.camera, this.view.canvas);
    c.setSize(size);
    c.addEventListener("change", () => this.view.invalidate());
    c.addEventListener("dragging-changed", (e) => {
      const on = (e as unknown as { value: boolean }).value;
      this.view.orbit.enabled = !on;
      this.view.interacting = on;
      const other = kind === "axis" ? this.graspCtl : this.axisCtl;
      if (on) {
        this.dragging = kind;
        other.enabled = false;
      } else {
        this.dragging = null;
        other.enabled = this.attached;
        const a = this.current();
        if (a) this.onRelease(kind, a);
      }
    });
    c.addEventListener("objectChange", () => {
      const a = this.current();
      if (a) this.onDrag(a);
    });
    const helper = c.getHelper();
    helper.name = `${kind} gizmo`;
    this.helpers.push(helper);
    this.view.scene.add(helper);
    return c;
  }

  setMode(mode: HandleMode): void {
    this.mode = mode;
    for (const c of [this.axisCtl, this.graspCtl]) {
      c.setMode(mode);
      c.setSpace(mode === "rotate" ? "local" : "world");
    }
    // Turning the axis about itself, or the force about itself, changes nothing.
    this.axisCtl.showZ = mode === "translate";
    this.graspCtl.showX = mode === "translate";
    this.axisCtl.showX = this.axisCtl.showY = true;
    this.graspCtl.showY = this.graspCtl.showZ = true;
    this.view.invalidate();
  }

  /** Follows the world model's affordance (unless a handle is held); null hides them. */
  show(a: Aff | null, enabled: boolean): void {
    if (this.dragging) return;
    this.base = a;
    if (!a || !enabled) {
      if (this.attached) {
        this.axisCtl.detach();
        this.graspCtl.detach();
        this.attached = false;
      }
      this.view.invalidate();
      return;
    }
    this.axisObject.position.copy(a.axisPoint);
    this.axisObject.quaternion.setFromUnitVectors(Z, a.axisDir);
    this.graspObject.position.copy(a.grasp);
    this.graspObject.quaternion.setFromUnitVectors(X, a.force);
    this.axisObject.updateMatrixWorld();
    this.graspObject.updateMatrixWorld();
    if (!this.attached) {
      this.axisCtl.attach(this.axisObject);
      this.graspCtl.attach(this.graspObject);
      this.attached = true;
    }
    this.axisCtl.enabled = this.graspCtl.enabled = true;
    this.sync();
    this.view.invalidate();
  }

  get visible(): boolean {
    return this.attached;
  }

  /** Suspends both (a rectangle is being drawn); restores them after. */
  suspend(on: boolean): void {
    this.axisCtl.enabled = this.graspCtl.enabled = !on && this.attached;
  }

  /** The affordance with the handles' axis and grasp. */
  current(): Aff | null {
    if (!this.base) return null;
    return {
      ...this.base,
      axisPoint: this.axisObject.position.clone(),
      axisDir: Z.clone().applyQuaternion(this.axisObject.quaternion).normalize(),
      grasp: this.graspObject.position.clone(),
      force: X.clone().applyQuaternion(this.graspObject.quaternion).normalize(),
    };
  }
}
