// Wire geometry (sensor.proto's Vector3, Quaternion, Transform) to and from three.js.
import { create } from "@bufbuild/protobuf";
import * as THREE from "three";
import {
  QuaternionSchema,
  TransformSchema,
  Vector3Schema,
  type Transform,
  type Vector3 as PbVector3,
} from "./gen/surrogate/v1/sensor_pb";

export function vec(v: PbVector3 | undefined): THREE.Vector3 {
  return v ? new THREE.Vector3(v.x, v.y, v.z) : new THREE.Vector3();
}

export function pbVec(v: THREE.Vector3 | [number, number, number]): PbVector3 {
  const [x, y, z] = Array.isArray(v) ? v : [v.x, v.y, v.z];
  return create(Vector3Schema, { x, y, z });
}

/** `a_from_b` on the wire as a matrix: p_in_a = M * p_in_b. Absent parts are identity. */
export function matrixOf(t: Transform | undefined): THREE.Matrix4 {
  const m = new THREE.Matrix4();
  if (!t) return m;
  const p = vec(t.translation);
  const r = t.rotation;
  const q = r ? new THREE.Quaternion(r.x, r.y, r.z, r.w).normalize() : new THREE.Quaternion();
  return m.compose(p, q, new THREE.Vector3(1, 1, 1));
}

export function transformOf(m: THREE.Matrix4): Transform {
  const p = new THREE.Vector3();
  const q = new THREE.Quaternion();
  const s = new THREE.Vector3();
  m.decompose(p, q, s);
  q.normalize();
  return create(TransformSchema, {
    translation: pbVec(p),
    rotation: create(QuaternionSchema, { x: q.x, y: q.y, z: q.z, w: q.w }),
  });
}

/** Optical frames look down +z with +y down; three's cameras down -z with +y up. */
export const OPTICAL_FROM_THREE_CAMERA = new THREE.Matrix4().makeRotationX(Math.PI);

export function fmt(v: number | undefined, digits = 3): string {
  return v === undefined || !Number.isFinite(v) ? "–" : v.toFixed(digits);
}

export function fmtVec(v: PbVector3 | THREE.Vector3 | undefined, digits = 3): string {
  return v ? `(${fmt(v.x, digits)}, ${fmt(v.y, digits)}, ${fmt(v.z, digits)})` : "–";
}

export const DEG = Math.PI / 180;
