// What the robot proposes, drawn in the scene: the suggestions' centroids, the fitted joint
// (revolute: the circle the grasp point runs on and the axis; prismatic: an arrow), its
// uncertainty cone, the other hypotheses, the grasp candidates, the joint estimated from the
// motion, and the trajectory preview (computed here, so it follows the handles live).
import * as THREE from "three";
import { JointKind } from "./gen/surrogate/v1/simulator_pb";
import type { Affordance, WorldState } from "./gen/surrogate/v1/session_pb";
import { DEG, vec } from "./math";
import { changeKey } from "./world";

/** An affordance in three.js terms. */
export interface Aff {
  joint: JointKind;
  axisPoint: THREE.Vector3;
  axisDir: THREE.Vector3;
  grasp: THREE.Vector3;
  force: THREE.Vector3;
  goal: number;
}

export function affOf(a: Affordance | undefined): Aff | null {
  if (!a) return null;
  const axisDir = vec(a.axisDirectionInBase);
  const force = vec(a.forceDirectionInBase);
  if (axisDir.lengthSq() < 1e-12) return null;
  return {
    joint: a.joint,
    axisPoint: vec(a.axisPointInBase),
    axisDir: axisDir.normalize(),
    grasp: vec(a.graspPointInBase),
    force: force.lengthSq() > 1e-12 ? force.normalize() : new THREE.Vector3(1, 0, 0),
    goal: a.goal,
  };
}

/** The point on the axis nearest the grasp point, and the radius of the grasp point's circle. */
export function circleOf(a: Aff): { centre: THREE.Vector3; radius: number } {
  const r = a.grasp.clone().sub(a.axisPoint);
  const centre = a.axisPoint.clone().addScaledVector(a.axisDir, r.dot(a.axisDir));
  return { centre, radius: a.grasp.distanceTo(centre) };
}

/**
 * The grasp point's path for the goal, signed as the robot signs it (session_robot's
 * motion_of): the part first moves along the force.
 */
export function trajectoryOf(a: Aff, steps = 48): THREE.Vector3[] {
  const goal = Math.abs(a.goal);
  if (a.joint === JointKind.PRISMATIC) {
    const dir = a.axisDir.dot(a.force) < 0 ? a.axisDir.clone().negate() : a.axisDir.clone();
    return [a.grasp.clone(), a.grasp.clone().addScaledVector(dir, goal)];
  }
  const lever = a.grasp.clone().sub(a.axisPoint);
  const axis = a.axisDir.clone().cross(lever).dot(a.force) < 0 ? a.axisDir.clone().negate() : a.axisDir.clone();
  const out: THREE.Vector3[] = [];
  for (let i = 0; i <= steps; i++) {
    const q = new THREE.Quaternion().setFromAxisAngle(axis, (goal * i) / steps);
    out.push(lever.clone().applyQuaternion(q).add(a.axisPoint));
  }
  return out;
}

function mat(color: number, opacity = 1): THREE.MeshBasicMaterial {
  return new THREE.MeshBasicMaterial({ color, transparent: true, opacity, depthTest: false, depthWrite: false });
}

function lineMat(color: number, opacity = 1): THREE.LineBasicMaterial {
  return new THREE.LineBasicMaterial({ color, transparent: true, opacity, depthTest: false, depthWrite: false });
}

/** A thin rod from a to b. */
function rod(a: THREE.Vector3, b: THREE.Vector3, radius: number, material: THREE.Material): THREE.Mesh {
  const len = a.distanceTo(b);
  const g = new THREE.CylinderGeometry(radius, radius, Math.max(len, 1e-6), 10);
  const m = new THREE.Mesh(g, material);
  m.position.copy(a).add(b).multiplyScalar(0.5);
  m.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), b.clone().sub(a).normalize());
  return m;
}

/** An arrow ending at `tip`, along `dir`. */
function arrow(tip: THREE.Vector3, dir: THREE.Vector3, len: number, radius: number, material: THREE.Material) {
  const g = new THREE.Group();
  const d = dir.clone().normalize();
  const head = Math.min(len * 0.35, 0.04);
  const start = tip.clone().addScaledVector(d, -len);
  const neck = tip.clone().addScaledVector(d, -head);
  g.add(rod(start, neck, radius, material));
  const cone = new THREE.Mesh(new THREE.ConeGeometry(radius * 3, head, 12), material);
  cone.position.copy(neck).addScaledVector(d, head / 2);
  cone.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), d);
  g.add(cone);
  return g;
}

function polyline(points: THREE.Vector3[], material: THREE.LineBasicMaterial, loop = false): THREE.Line {
  const g = new THREE.BufferGeometry().setFromPoints(points);
  return loop ? new THREE.LineLoop(g, material) : new THREE.Line(g, material);
}

function circlePoints(centre: THREE.Vector3, axis: THREE.Vector3, start: THREE.Vector3, n = 72): THREE.Vector3[] {
  const r = start.clone().sub(centre);
  const out: THREE.Vector3[] = [];
  for (let i = 0; i < n; i++) {
    const q = new THREE.Quaternion().setFromAxisAngle(axis, (2 * Math.PI * i) / n);
    out.push(r.clone().applyQuaternion(q).add(centre));
  }
  return out;
}

function dispose(o: THREE.Object3D): void {
  o.traverse((c) => {
    const m = c as THREE.Mesh;
    m.geometry?.dispose();
  });
}

export const COLORS = {
  axis: 0x36e27a,
  proposed: 0x8a9099,
  hypothesis: 0x6b8cff,
  force: 0xff9f1c,
  grasp: 0xffffff,
  trajectory: 0xffd23f,
  estimate: 0xff4fd8,
  cone: 0x36e27a,
  suggestion: 0xff8c1a,
};

export class Overlays {
  readonly group = new THREE.Group();
  private fixed = new THREE.Group();
  private live = new THREE.Group();
  private state: WorldState | null = null;

  constructor() {
    this.group.name = "overlays";
    this.group.renderOrder = 8;
    this.group.add(this.fixed, this.live);
  }

  private key = "";

  /** Rebuilds what depends on the world model only (not on the handles). */
  update(s: WorldState, affordanceNow: Aff | null): void {
    this.state = s;
    // Progress comes a few times a second; rebuild only when what is drawn changed.
    const key = changeKey([
      s.suggestions,
      s.currentSuggestion,
      s.segmentPoints,
      s.hypotheses,
      s.chosenHypothesis,
      s.affordanceProposed,
      s.affordance,
      s.grasps,
      s.chosenGrasp,
      s.estimate,
    ]);
    if (key === this.key) return;
    this.key = key;
    dispose(this.fixed);
    this.fixed.clear();
    // Suggestions: their centroids, the current one larger, with its normal.
    s.suggestions.forEach((g, i) => {
      const current = i === s.currentSuggestion && s.segmentPoints === undefined;
      const c = vec(g.centroid);
      const m = new THREE.Mesh(
        new THREE.SphereGeometry(current ? 0.012 : 0.007, 12, 8),
        mat(COLORS.suggestion, current ? 1 : 0.6),
      );
      m.position.copy(c);
      this.fixed.add(m);
      if (current && g.normal)
        this.fixed.add(
          arrow(c.clone().addScaledVector(vec(g.normal), 0.08), vec(g.normal), 0.08, 0.002, mat(COLORS.suggestion)),
        );
    });
    // Other hypotheses: faint axes.
    s.hypotheses.forEach((h, i) => {
      if (i === s.chosenHypothesis) return;
      const a = affOf(h.affordance);
      if (a) this.fixed.add(this.axisLine(a, COLORS.hypothesis, 0.35));
    });
    // The axis as fitted, when the supervisor has moved it.
    const proposed = affOf(s.affordanceProposed);
    const now = affOf(s.affordance);
    if (proposed && now && !sameAxis(proposed, now)) this.fixed.add(this.axisLine(proposed, COLORS.proposed, 0.5));
    // Uncertainty of the chosen hypothesis: a cone about the axis.
    const chosen = s.chosenHypothesis !== undefined ? s.hypotheses[s.chosenHypothesis] : undefined;
    if (now && chosen) {
      const half = Math.max(chosen.axisDirectionStdRad, 1 * DEG);
      const centre = now.joint === JointKind.REVOLUTE ? circleOf(now).centre : now.grasp;
      this.fixed.add(cone(centre, now.axisDir, half, 0.18));
    }
    // Grasp candidates: arrows along the approach into the grasp position.
    s.grasps.forEach((g, i) => {
      const chosenGrasp = i === s.chosenGrasp;
      const q = Math.min(Math.max(g.quality, 0), 1);
      const color = g.reachable ? new THREE.Color().setHSL(q * 0.33, 0.9, 0.5).getHex() : 0x6a6f76;
      const material = mat(chosenGrasp ? 0xffffff : color, chosenGrasp ? 1 : g.reachable ? 0.85 : 0.45);
      const len = chosenGrasp ? 0.12 : 0.07;
      const a = arrow(vec(g.positionInBase), vec(g.approachInBase), len, chosenGrasp ? 0.003 : 0.0014, material);
      a.name = `grasp ${i}`;
      this.fixed.add(a);
    });
    // The joint from the observed motion: its axis beside the supervisor's.
    const e = s.estimate;
    if (e && e.axisDirectionInBase && now) {
      const d = vec(e.axisDirectionInBase);
      if (d.lengthSq() > 0.25) {
        const through = now.joint === JointKind.REVOLUTE ? circleOf(now).centre : now.grasp;
        const p0 = through.clone().addScaledVector(d.normalize(), -0.25);
        const p1 = through.clone().addScaledVector(d, 0.25);
        this.fixed.add(rod(p0, p1, 0.0025, mat(COLORS.estimate, 0.9)));
      }
    }
    this.updateLive(affordanceNow);
  }

  /** The affordance as it is now (following the handles while they move). */
  updateLive(a: Aff | null): void {
    dispose(this.live);
    this.live.clear();
    if (!a) return;
    this.live.add(this.axisLine(a, COLORS.axis, 1));
    if (a.joint === JointKind.REVOLUTE) {
      const { centre, radius } = circleOf(a);
      if (radius > 1e-4)
        this.live.add(polyline(circlePoints(centre, a.axisDir, a.grasp), lineMat(COLORS.axis, 0.8), true));
      const foot = new THREE.Mesh(new THREE.SphereGeometry(0.006, 10, 8), mat(COLORS.axis));
      foot.position.copy(centre);
      this.live.add(foot);
    } else {
      this.live.add(arrow(a.grasp.clone().addScaledVector(a.axisDir, 0.15), a.axisDir, 0.15, 0.003, mat(COLORS.axis)));
    }
    // Grasp point and the initial force.
    const gp = new THREE.Mesh(new THREE.SphereGeometry(0.008, 14, 10), mat(COLORS.grasp));
    gp.position.copy(a.grasp);
    this.live.add(gp);
    this.live.add(arrow(a.grasp.clone().addScaledVector(a.force, 0.1), a.force, 0.1, 0.0025, mat(COLORS.force)));
    // The trajectory preview.
    const path = trajectoryOf(a);
    if (path.length > 1) {
      this.live.add(polyline(path, lineMat(COLORS.trajectory)));
      const end = new THREE.Mesh(new THREE.SphereGeometry(0.007, 12, 8), mat(COLORS.trajectory));
      end.position.copy(path[path.length - 1]);
      this.live.add(end);
    }
  }

  private axisLine(a: Aff, color: number, opacity: number): THREE.Object3D {
    const through = a.joint === JointKind.REVOLUTE ? circleOf(a).centre : a.axisPoint;
    const half = 0.3;
    const p0 = through.clone().addScaledVector(a.axisDir, -half);
    const p1 = through.clone().addScaledVector(a.axisDir, half);
    return rod(p0, p1, opacity >= 1 ? 0.003 : 0.0015, mat(color, opacity));
  }

  get world(): WorldState | null {
    return this.state;
  }
}

function sameAxis(a: Aff, b: Aff): boolean {
  return a.axisPoint.distanceTo(b.axisPoint) < 1e-6 && a.axisDir.distanceTo(b.axisDir) < 1e-6;
}

/** A double cone with its apex at `apex`, opening both ways along `dir` by `half` radians. */
function cone(apex: THREE.Vector3, dir: THREE.Vector3, half: number, len: number): THREE.Group {
  const g = new THREE.Group();
  const r = len * Math.tan(Math.min(half, 80 * DEG));
  for (const sign of [1, -1]) {
    const geo = new THREE.ConeGeometry(r, len, 32, 1, true);
    geo.translate(0, -len / 2, 0); // apex at the origin, opening along -y
    const m = new THREE.Mesh(
      geo,
      new THREE.MeshBasicMaterial({
        color: COLORS.cone,
        transparent: true,
        opacity: 0.16,
        side: THREE.DoubleSide,
        depthTest: false,
        depthWrite: false,
      }),
    );
    m.position.copy(apex);
    m.quaternion.setFromUnitVectors(new THREE.Vector3(0, -1, 0), dir.clone().multiplyScalar(sign));
    g.add(m);
  }
  g.name = "uncertainty cone";
  return g;
}
