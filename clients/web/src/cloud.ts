// PointCloud2 decoding (fields by name, offset and datatype; NaN points skipped) and the
// drawn cloud: the frame's points in its camera's optical frame, placed in the base frame
// by the frame's base_from_camera, coloured by RGB, depth or segment.
import * as THREE from "three";
import { PointFieldDatatype, type PointCloud2 } from "./gen/surrogate/v1/sensor_pb";

export interface DecodedCloud {
  count: number;
  /** x, y, z per point, in the cloud's frame. */
  positions: Float32Array;
  /** r, g, b per point (absent when the cloud has no colour). */
  colors: Uint8Array | null;
}

type Reader = (view: DataView, at: number, little: boolean) => number;

function reader(datatype: PointFieldDatatype): Reader | null {
  switch (datatype) {
    case PointFieldDatatype.FLOAT32:
      return (v, at, le) => v.getFloat32(at, le);
    case PointFieldDatatype.FLOAT64:
      return (v, at, le) => v.getFloat64(at, le);
    case PointFieldDatatype.INT8:
      return (v, at) => v.getInt8(at);
    case PointFieldDatatype.UINT8:
      return (v, at) => v.getUint8(at);
    case PointFieldDatatype.INT16:
      return (v, at, le) => v.getInt16(at, le);
    case PointFieldDatatype.UINT16:
      return (v, at, le) => v.getUint16(at, le);
    case PointFieldDatatype.INT32:
      return (v, at, le) => v.getInt32(at, le);
    case PointFieldDatatype.UINT32:
      return (v, at, le) => v.getUint32(at, le);
    default:
      return null;
  }
}

/** Decodes x, y, z (any numeric type) and rgb (packed 0x00RRGGBB, uint32 or float32 bits). */
export function decodeCloud(pc: PointCloud2 | undefined): DecodedCloud {
  const empty = { count: 0, positions: new Float32Array(0), colors: null };
  if (!pc || pc.data.length === 0 || pc.pointStep === 0) return empty;
  const field = (name: string) => pc.fields.find((f) => f.name === name);
  const fx = field("x");
  const fy = field("y");
  const fz = field("z");
  if (!fx || !fy || !fz) return empty;
  const rx = reader(fx.datatype);
  const ry = reader(fy.datatype);
  const rz = reader(fz.datatype);
  if (!rx || !ry || !rz) return empty;
  const frgb = field("rgb") ?? field("rgba");
  const le = !pc.isBigendian;
  const data = pc.data;
  const view = new DataView(data.buffer, data.byteOffset, data.byteLength);
  const width = pc.width;
  const height = Math.max(pc.height, 1);
  const rowStep = pc.rowStep || width * pc.pointStep;
  const n = width * height;
  const positions = new Float32Array(n * 3);
  const colors = frgb ? new Uint8Array(n * 3) : null;
  const ox = fx.offset;
  const oy = fy.offset;
  const oz = fz.offset;
  const oc = frgb ? frgb.offset : 0;
  const fast =
    le &&
    fx.datatype === PointFieldDatatype.FLOAT32 &&
    fy.datatype === PointFieldDatatype.FLOAT32 &&
    fz.datatype === PointFieldDatatype.FLOAT32;
  let count = 0;
  for (let v = 0; v < height; v++) {
    const row = v * rowStep;
    if (row + width * pc.pointStep > data.byteLength) break;
    for (let u = 0; u < width; u++) {
      const at = row + u * pc.pointStep;
      const x = fast ? view.getFloat32(at + ox, true) : rx(view, at + ox, le);
      const y = fast ? view.getFloat32(at + oy, true) : ry(view, at + oy, le);
      const z = fast ? view.getFloat32(at + oz, true) : rz(view, at + oz, le);
      if (!(Number.isFinite(x) && Number.isFinite(y) && Number.isFinite(z))) continue;
      const k = count * 3;
      positions[k] = x;
      positions[k + 1] = y;
      positions[k + 2] = z;
      if (colors) {
        const c = view.getUint32(at + oc, le);
        colors[k] = (c >> 16) & 0xff;
        colors[k + 1] = (c >> 8) & 0xff;
        colors[k + 2] = c & 0xff;
      }
      count++;
    }
  }
  return { count, positions, colors };
}

export type ColorMode = "rgb" | "depth" | "segment";

/** Turbo-like colormap, t in [0, 1]: near is red, far is blue. */
export function colormap(t: number, out: Uint8Array, at: number): void {
  const s = Math.min(Math.max(1 - t, 0), 1);
  // Mikhailov's polynomial fit of Google's Turbo.
  const r = 0.1357 + s * (4.6154 + s * (-42.6603 + s * (132.1311 + s * (-152.9424 + s * 59.2864))));
  const g = 0.0914 + s * (2.1942 + s * (4.843 + s * (-14.185 + s * (4.2773 + s * 2.8296))));
  const b = 0.1067 + s * (12.6419 + s * (-60.582 + s * (110.3628 + s * (-89.9031 + s * 27.3482))));
  out[at] = Math.round(Math.min(Math.max(r, 0), 1) * 255);
  out[at + 1] = Math.round(Math.min(Math.max(g, 0), 1) * 255);
  out[at + 2] = Math.round(Math.min(Math.max(b, 0), 1) * 255);
}

/** The drawn cloud. */
export class CloudView {
  readonly points: THREE.Points;
  private geometry = new THREE.BufferGeometry();
  private material: THREE.ShaderMaterial;
  private cloud: DecodedCloud = { count: 0, positions: new Float32Array(0), colors: null };
  private mode: ColorMode = "rgb";
  /** The frame shown, and where its camera was. */
  frameId = 0n;
  baseFromCamera = new THREE.Matrix4();

  constructor() {
    // Each point is drawn as big as the sensor pixels it stands for (stride x depth / f), so
    // the cloud looks like a surface from the sensor's pose and stays one when zoomed.
    this.material = new THREE.ShaderMaterial({
      vertexColors: true,
      uniforms: {
        sizePerDepth: { value: (2 * 1.2) / 525 },
        viewportHeight: { value: 800 },
      },
      vertexShader: `
        uniform float sizePerDepth;
        uniform float viewportHeight;
        varying vec3 vColor;
        void main() {
          vColor = color.rgb;
          vec4 mv = modelViewMatrix * vec4(position, 1.0);
          gl_Position = projectionMatrix * mv;
          float world = sizePerDepth * length(position);
          gl_PointSize = clamp(world * projectionMatrix[1][1] * viewportHeight * 0.5 / max(-mv.z, 1e-3), 1.0, 64.0);
        }`,
      fragmentShader: `
        varying vec3 vColor;
        void main() {
          gl_FragColor = vec4(vColor, 1.0);
        }`,
    });
    this.points = new THREE.Points(this.geometry, this.material);
    this.points.matrixAutoUpdate = false;
    this.points.frustumCulled = false;
    this.points.name = "cloud";
    this.points.onBeforeRender = (renderer) => {
      const size = renderer.getDrawingBufferSize(new THREE.Vector2());
      this.material.uniforms.viewportHeight.value = size.y;
    };
  }

  /** Point size as a multiple of the sensor pixels a point stands for. */
  private scale = 1.2;
  private stride = 2;

  setPointScale(k: number): void {
    this.scale = k;
    this.material.uniforms.sizePerDepth.value = (this.stride * k) / 525;
  }

  /** The stride and focal length (pixels) of the frames shown. */
  setSampling(stride: number, fSensor: number): void {
    this.stride = stride;
    this.material.uniforms.sizePerDepth.value = (stride * this.scale) / (fSensor || 525);
  }

  get count(): number {
    return this.cloud.count;
  }

  setMode(mode: ColorMode): void {
    this.mode = mode;
    this.recolor();
  }

  show(cloud: DecodedCloud, frameId: bigint, baseFromCamera: THREE.Matrix4): void {
    this.cloud = cloud;
    this.frameId = frameId;
    this.baseFromCamera.copy(baseFromCamera);
    this.points.matrix.copy(baseFromCamera);
    this.points.matrixWorldNeedsUpdate = true;
    this.reserve(cloud.count);
    const pos = this.posAttr!;
    (pos.array as Float32Array).set(cloud.positions.subarray(0, cloud.count * 3));
    pos.clearUpdateRanges();
    pos.addUpdateRange(0, cloud.count * 3);
    pos.needsUpdate = true;
    this.recolor();
    this.geometry.setDrawRange(0, cloud.count);
  }

  private posAttr: THREE.BufferAttribute | null = null;
  private colorAttr: THREE.BufferAttribute | null = null;

  /**
   * One pair of GPU buffers, reused frame after frame (updated in place): new buffers each
   * frame would pile up in the GPU process, which software WebGL pays for dearly.
   */
  private reserve(n: number): void {
    if (this.posAttr && this.posAttr.count >= n) return;
    const capacity = Math.max(n, 640 * 480);
    this.geometry.dispose();
    this.posAttr = new THREE.BufferAttribute(new Float32Array(capacity * 3), 3).setUsage(THREE.DynamicDrawUsage);
    this.colorAttr = new THREE.BufferAttribute(new Uint8Array(capacity * 3), 3, true).setUsage(THREE.DynamicDrawUsage);
    this.geometry.setAttribute("position", this.posAttr);
    this.geometry.setAttribute("color", this.colorAttr);
  }

  private recolor(): void {
    const n = this.cloud.count;
    this.reserve(n);
    const out = this.colorAttr!.array as Uint8Array;
    const p = this.cloud.positions;
    const c = this.cloud.colors;
    if (this.mode === "depth") {
      // Distance from the camera, equalised over the frame: colour by rank, so the few
      // metres of a table top are as well spread as the floor behind it.
      const d = new Float32Array(n);
      for (let i = 0; i < n; i++) d[i] = Math.hypot(p[3 * i], p[3 * i + 1], p[3 * i + 2]);
      const sample = Float32Array.from(d.filter((_, i) => i % 61 === 0)).sort();
      const m = sample.length;
      for (let i = 0; i < n; i++) {
        let lo = 0;
        let hi = m;
        while (lo < hi) {
          const mid = (lo + hi) >> 1;
          if (sample[mid] < d[i]) lo = mid + 1;
          else hi = mid;
        }
        colormap(m > 0 ? lo / m : 0, out, 3 * i);
      }
    } else {
      const dim = this.mode === "segment";
      for (let i = 0; i < n * 3; i++) {
        const v = c ? c[i] : 170;
        out[i] = dim ? 30 + v * 0.25 : v;
      }
    }
    const attr = this.colorAttr!;
    attr.clearUpdateRanges();
    attr.addUpdateRange(0, n * 3);
    attr.needsUpdate = true;
  }
}

/** Points already in the base frame (selection and segment highlights). */
export class HighlightPoints {
  readonly points: THREE.Points;
  private geometry = new THREE.BufferGeometry();
  private material: THREE.PointsMaterial;
  count = 0;

  constructor(color: number, size: number, name: string) {
    this.material = new THREE.PointsMaterial({
      color,
      size,
      sizeAttenuation: false,
      depthTest: false,
      transparent: true,
      opacity: 0.9,
    });
    this.points = new THREE.Points(this.geometry, this.material);
    this.points.renderOrder = 5;
    this.points.frustumCulled = false;
    this.points.name = name;
  }

  setSize(px: number): void {
    this.material.size = px;
  }

  setOpacity(a: number): void {
    this.material.opacity = a;
  }

  show(cloud: DecodedCloud): void {
    this.count = cloud.count;
    this.geometry.dispose();
    this.geometry = new THREE.BufferGeometry();
    this.geometry.setAttribute("position", new THREE.BufferAttribute(cloud.positions.slice(0, cloud.count * 3), 3));
    this.points.geometry = this.geometry;
  }

  clear(): void {
    this.show({ count: 0, positions: new Float32Array(0), colors: null });
  }

  /** Centroid of the points (undefined when empty). */
  centroid(): THREE.Vector3 | undefined {
    const pos = this.geometry.getAttribute("position");
    if (!pos || this.count === 0) return undefined;
    const c = new THREE.Vector3();
    for (let i = 0; i < this.count; i++) c.add(new THREE.Vector3(pos.getX(i), pos.getY(i), pos.getZ(i)));
    return c.divideScalar(this.count);
  }
}
