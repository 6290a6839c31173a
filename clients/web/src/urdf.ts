// A URDF as a three.js tree: links with their collision geometry (box, cylinder, sphere;
// meshes are skipped), joints with origin, axis and type (revolute, continuous, prismatic,
// fixed; mimic joints follow their leader).
import * as THREE from "three";

export interface UrdfGeometry {
  kind: "box" | "cylinder" | "sphere";
  size: [number, number, number];
  radius: number;
  length: number;
}

export interface UrdfLink {
  name: string;
  collisions: Array<{ origin: THREE.Matrix4; geometry: UrdfGeometry }>;
}

export interface UrdfJoint {
  name: string;
  type: string;
  parent: string;
  child: string;
  origin: THREE.Matrix4;
  axis: THREE.Vector3;
  mimic?: { joint: string; multiplier: number; offset: number };
}

export interface Urdf {
  name: string;
  links: Map<string, UrdfLink>;
  joints: UrdfJoint[];
  root: string;
}

function numbers(s: string | null, n: number, fallback: number[]): number[] {
  if (!s) return fallback;
  const v = s.trim().split(/\s+/).map(Number);
  return v.length >= n && v.every(Number.isFinite) ? v.slice(0, n) : fallback;
}

/** URDF origin: translation xyz and fixed-axis roll, pitch, yaw (R = Rz(y) Ry(p) Rx(r)). */
function origin(el: Element | null): THREE.Matrix4 {
  const m = new THREE.Matrix4();
  if (!el) return m;
  const [x, y, z] = numbers(el.getAttribute("xyz"), 3, [0, 0, 0]);
  const [r, p, yaw] = numbers(el.getAttribute("rpy"), 3, [0, 0, 0]);
  const q = new THREE.Quaternion().setFromEuler(new THREE.Euler(r, p, yaw, "ZYX"));
  return m.compose(new THREE.Vector3(x, y, z), q, new THREE.Vector3(1, 1, 1));
}

function children(el: Element, tag: string): Element[] {
  return Array.from(el.children).filter((c) => c.tagName === tag);
}

export function parseUrdf(xml: string): Urdf {
  const doc = new DOMParser().parseFromString(xml, "application/xml");
  const robot = doc.documentElement;
  if (!robot || robot.tagName !== "robot") throw new Error("not a URDF: no <robot> element");
  const links = new Map<string, UrdfLink>();
  for (const l of children(robot, "link")) {
    const name = l.getAttribute("name") ?? "";
    const collisions: UrdfLink["collisions"] = [];
    for (const c of children(l, "collision")) {
      const g = children(c, "geometry")[0]?.children[0];
      if (!g) continue;
      const o = origin(children(c, "origin")[0] ?? null);
      if (g.tagName === "box") {
        const size = numbers(g.getAttribute("size"), 3, [0, 0, 0]) as [number, number, number];
        collisions.push({ origin: o, geometry: { kind: "box", size, radius: 0, length: 0 } });
      } else if (g.tagName === "cylinder") {
        const radius = Number(g.getAttribute("radius") ?? 0);
        const length = Number(g.getAttribute("length") ?? 0);
        collisions.push({ origin: o, geometry: { kind: "cylinder", size: [0, 0, 0], radius, length } });
      } else if (g.tagName === "sphere") {
        const radius = Number(g.getAttribute("radius") ?? 0);
        collisions.push({ origin: o, geometry: { kind: "sphere", size: [0, 0, 0], radius, length: 0 } });
      }
    }
    links.set(name, { name, collisions });
  }
  const joints: UrdfJoint[] = [];
  for (const j of children(robot, "joint")) {
    const axis = new THREE.Vector3(...numbers(children(j, "axis")[0]?.getAttribute("xyz") ?? null, 3, [1, 0, 0]));
    const m = children(j, "mimic")[0];
    joints.push({
      name: j.getAttribute("name") ?? "",
      type: j.getAttribute("type") ?? "fixed",
      parent: children(j, "parent")[0]?.getAttribute("link") ?? "",
      child: children(j, "child")[0]?.getAttribute("link") ?? "",
      origin: origin(children(j, "origin")[0] ?? null),
      axis: axis.lengthSq() > 0 ? axis.normalize() : new THREE.Vector3(1, 0, 0),
      mimic: m
        ? {
            joint: m.getAttribute("joint") ?? "",
            multiplier: Number(m.getAttribute("multiplier") ?? 1),
            offset: Number(m.getAttribute("offset") ?? 0),
          }
        : undefined,
    });
  }
  const childLinks = new Set(joints.map((j) => j.child));
  const root = [...links.keys()].find((l) => !childLinks.has(l)) ?? "";
  return { name: robot.getAttribute("name") ?? "robot", links, joints, root };
}

function mesh(g: UrdfGeometry, material: THREE.Material): THREE.Mesh {
  switch (g.kind) {
    case "box":
      return new THREE.Mesh(new THREE.BoxGeometry(...g.size), material);
    case "cylinder": {
      const geo = new THREE.CylinderGeometry(g.radius, g.radius, g.length, 24);
      geo.rotateX(Math.PI / 2); // three's cylinders run along y, URDF's along z
      return new THREE.Mesh(geo, material);
    }
    case "sphere":
      return new THREE.Mesh(new THREE.SphereGeometry(g.radius, 18, 12), material);
  }
}

/** One drawn copy of the robot. */
export class RobotModel {
  /** Holds the tree; placed so that `baseLink` sits at the scene's origin. */
  readonly object = new THREE.Group();
  private tree = new THREE.Group();
  private linkObjects = new Map<string, THREE.Object3D>();
  private motions = new Map<string, { joint: UrdfJoint; object: THREE.Object3D }>();
  private values = new Map<string, number>();

  constructor(
    readonly urdf: Urdf,
    material: THREE.Material,
    readonly baseLink: string,
    /** Draw only these links (all when absent). */
    only?: Set<string>,
  ) {
    this.object.add(this.tree);
    this.object.matrixAutoUpdate = false;
    for (const link of urdf.links.values()) {
      const o = new THREE.Group();
      o.name = link.name;
      if (!only || only.has(link.name)) {
        for (const c of link.collisions) {
          const m = mesh(c.geometry, material);
          m.matrixAutoUpdate = false;
          m.matrix.copy(c.origin);
          m.renderOrder = 2;
          o.add(m);
        }
      }
      this.linkObjects.set(link.name, o);
    }
    this.tree.add(this.linkObjects.get(urdf.root) ?? new THREE.Group());
    for (const j of urdf.joints) {
      const parent = this.linkObjects.get(j.parent);
      const child = this.linkObjects.get(j.child);
      if (!parent || !child) continue;
      const frame = new THREE.Group();
      frame.name = `${j.name} origin`;
      frame.matrixAutoUpdate = false;
      frame.matrix.copy(j.origin);
      const motion = new THREE.Group();
      motion.name = j.name;
      motion.matrixAutoUpdate = false;
      parent.add(frame);
      frame.add(motion);
      motion.add(child);
      this.motions.set(j.name, { joint: j, object: motion });
    }
    this.apply();
  }

  /** Links at and below the given joints (what a chain moves). */
  static linksBelow(urdf: Urdf, jointNames: string[]): Set<string> {
    const out = new Set<string>();
    const stack = urdf.joints.filter((j) => jointNames.includes(j.name)).map((j) => j.child);
    while (stack.length) {
      const l = stack.pop()!;
      if (out.has(l)) continue;
      out.add(l);
      for (const j of urdf.joints) if (j.parent === l) stack.push(j.child);
    }
    return out;
  }

  set(name: string, value: number): void {
    this.values.set(name, value);
  }

  /** Sets joint values (names and positions in step) and updates the drawing. */
  setAll(names: string[], positions: number[]): void {
    names.forEach((n, i) => {
      if (i < positions.length && Number.isFinite(positions[i])) this.values.set(n, positions[i]);
    });
    this.apply();
  }

  value(name: string): number {
    const m = this.motions.get(name)?.joint.mimic;
    if (m) return (this.values.get(m.joint) ?? 0) * m.multiplier + m.offset;
    return this.values.get(name) ?? 0;
  }

  apply(): void {
    for (const { joint, object } of this.motions.values()) {
      const q = this.value(joint.name);
      if (joint.type === "revolute" || joint.type === "continuous") {
        object.matrix.makeRotationAxis(joint.axis, q);
      } else if (joint.type === "prismatic") {
        object.matrix.makeTranslation(joint.axis.x * q, joint.axis.y * q, joint.axis.z * q);
      } else {
        object.matrix.identity();
      }
      object.matrixWorldNeedsUpdate = true;
    }
    // Put the planning base at the origin: the scene is in its frame.
    this.object.matrix.identity();
    this.object.updateMatrixWorld(true);
    const base = this.linkObjects.get(this.baseLink);
    if (base) {
      const rootFromBase = new THREE.Matrix4().copy(this.tree.matrixWorld).invert().multiply(base.matrixWorld);
      this.object.matrix.copy(rootFromBase.invert());
    }
    this.object.matrixWorldNeedsUpdate = true;
    this.object.updateMatrixWorld(true);
  }

  /** A link's pose in the scene (base frame). */
  linkPose(name: string): THREE.Matrix4 | undefined {
    return this.linkObjects.get(name)?.matrixWorld.clone();
  }
}
