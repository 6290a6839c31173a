// The 3D view: everything in the robot's base frame (x forward, y left, z up), an orbiting
// camera that starts (and resets) at the sensor's pose with the sensor's field of view, and
// the view camera a rectangle is drawn in, as the service needs it (SelectionStep.view).
import { create } from "@bufbuild/protobuf";
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { CameraInfoSchema } from "./gen/surrogate/v1/sensor_pb";
import { ViewCameraSchema, type ViewCamera } from "./gen/surrogate/v1/affordance_pb";
import { OPTICAL_FROM_THREE_CAMERA, transformOf } from "./math";

THREE.Object3D.DEFAULT_UP.set(0, 0, 1);

function isSoftware(r: THREE.WebGLRenderer): boolean {
  const gl = r.getContext();
  const info = gl.getExtension("WEBGL_debug_renderer_info");
  const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
  return /swiftshader|llvmpipe|softpipe|lavapipe|software/i.test(name);
}

export class SceneView {
  readonly renderer: THREE.WebGLRenderer;
  readonly scene = new THREE.Scene();
  readonly camera: THREE.PerspectiveCamera;
  readonly orbit: OrbitControls;
  /** Called before each render (animations). */
  onFrame: Array<(now: number) => void> = [];
  private dirty = true;
  /** Software WebGL (SwiftShader, llvmpipe): render sparingly. */
  readonly software: boolean;
  interacting = false;
  /** Longest render since the test hook last read it, ms. */
  renderMs = 0;
  renders = 0;
  private continuous = 0;
  private sensorPose: { baseFromCamera: THREE.Matrix4; fovDeg: number; distance: number } | null = null;

  constructor(readonly canvas: HTMLCanvasElement) {
    this.renderer = new THREE.WebGLRenderer({
      canvas,
      // No multisampling: with software WebGL it costs more than the whole robot side.
      antialias: false,
      preserveDrawingBuffer: true, // tests read the pixels
      powerPreference: "low-power",
    });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.scene.background = new THREE.Color(0x15191e);
    this.camera = new THREE.PerspectiveCamera(49, 4 / 3, 0.02, 60);
    this.camera.position.set(-1.2, 0, 1.8);
    this.camera.up.set(0, 0, 1);
    this.orbit = new OrbitControls(this.camera, canvas);
    this.orbit.enableDamping = false;
    this.orbit.zoomSpeed = 1.2;
    this.orbit.target.set(0.6, 0, 0.8);
    this.orbit.update();
    this.orbit.addEventListener("change", () => this.invalidate());

    const grid = new THREE.GridHelper(6, 60, 0x55606c, 0x2c333b);
    grid.rotation.x = Math.PI / 2; // the helper lies in xz; the floor is the base frame's z = 0
    grid.name = "grid";
    this.scene.add(grid);
    const axes = new THREE.AxesHelper(0.3);
    axes.name = "base axes";
    this.scene.add(axes);
    this.scene.add(new THREE.HemisphereLight(0xdde6f0, 0x30343a, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.4);
    sun.position.set(1, 1, 3);
    this.scene.add(sun);

    new ResizeObserver(() => this.resize()).observe(canvas);
    this.resize();
    this.software = isSoftware(this.renderer);
    this.orbit.addEventListener("start", () => (this.interacting = true));
    this.orbit.addEventListener("end", () => (this.interacting = false));
    let lastRender = 0;
    const loop = (now: number) => {
      requestAnimationFrame(loop);
      for (const f of this.onFrame) f(now);
      // Only when something changed, and at most 20 renders a second. Software WebGL pays
      // for every point on the CPU, so there it renders at 2.5 a second (8 while the view is
      // moved), leaving the CPU to the robot's side on the same machine.
      const minMs = this.software ? (this.interacting ? 120 : 400) : 48;
      if ((this.dirty || this.continuous > 0) && now - lastRender >= minMs) {
        lastRender = now;
        this.dirty = false;
        const t0 = performance.now();
        this.renderer.render(this.scene, this.camera);
        this.renderMs = Math.max(this.renderMs, performance.now() - t0);
        this.renders++;
      }
    };
    requestAnimationFrame(loop);
  }

  invalidate(): void {
    this.dirty = true;
  }

  /** Keeps rendering every frame while held (an animation runs); returns the release. */
  holdContinuous(): () => void {
    this.continuous++;
    let released = false;
    return () => {
      if (!released) {
        released = true;
        this.continuous--;
      }
    };
  }

  private resize(): void {
    const w = Math.max(this.canvas.clientWidth, 1);
    const h = Math.max(this.canvas.clientHeight, 1);
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    // Resizing clears the drawing buffer: draw again at once, not at the next slot.
    this.renderer.render(this.scene, this.camera);
    this.renders++;
  }

  /** Remembers the sensor's pose and intrinsics for "reset view"; the first time, goes there. */
  setSensor(baseFromCamera: THREE.Matrix4, fy: number, imageHeight: number, distance: number): void {
    const first = this.sensorPose === null;
    const fovDeg = (2 * Math.atan(imageHeight / 2 / fy) * 180) / Math.PI;
    this.sensorPose = { baseFromCamera: baseFromCamera.clone(), fovDeg, distance };
    if (first) this.resetView();
  }

  /** The camera at the sensor's pose, looking where it looks, with its vertical field of view. */
  resetView(): void {
    const s = this.sensorPose;
    if (!s) return;
    const m = s.baseFromCamera.clone().multiply(OPTICAL_FROM_THREE_CAMERA);
    const pos = new THREE.Vector3();
    const q = new THREE.Quaternion();
    m.decompose(pos, q, new THREE.Vector3());
    const forward = new THREE.Vector3(0, 0, -1).applyQuaternion(q);
    this.camera.position.copy(pos);
    this.camera.quaternion.copy(q);
    this.camera.fov = s.fovDeg;
    this.camera.updateProjectionMatrix();
    this.orbit.target.copy(pos.clone().addScaledVector(forward, s.distance));
    this.orbit.update();
    this.invalidate();
  }

  /** A base-frame point in client (page) pixels; null behind the camera. */
  project(p: THREE.Vector3): { x: number; y: number } | null {
    this.camera.updateMatrixWorld();
    const v = p.clone().applyMatrix4(this.camera.matrixWorldInverse);
    if (v.z >= 0) return null;
    const ndc = p.clone().project(this.camera);
    const r = this.canvas.getBoundingClientRect();
    return { x: r.left + ((ndc.x + 1) / 2) * r.width, y: r.top + ((1 - ndc.y) / 2) * r.height };
  }

  /**
   * The view a rectangle is drawn in: pinhole intrinsics in the canvas's CSS pixels (ROS
   * convention: pixel centres at integer coordinates) and view_from_camera, the frame's
   * camera in the view's optical frame.
   */
  viewCamera(baseFromFrameCamera: THREE.Matrix4): ViewCamera {
    const w = Math.max(Math.round(this.canvas.clientWidth), 1);
    const h = Math.max(Math.round(this.canvas.clientHeight), 1);
    const fy = h / 2 / Math.tan((this.camera.fov * Math.PI) / 360);
    const fx = fy;
    const cx = w / 2 - 0.5;
    const cy = h / 2 - 0.5;
    this.camera.updateMatrixWorld();
    const baseFromViewOptical = this.camera.matrixWorld.clone().multiply(OPTICAL_FROM_THREE_CAMERA);
    const viewFromCamera = baseFromViewOptical.invert().multiply(baseFromFrameCamera);
    return create(ViewCameraSchema, {
      cameraInfo: create(CameraInfoSchema, {
        width: w,
        height: h,
        k: [fx, 0, cx, 0, fy, cy, 0, 0, 1],
        frameId: "gui_view_optical",
      }),
      viewFromCamera: transformOf(viewFromCamera),
    });
  }

  /** Canvas CSS pixels of a client point (ROS pixel convention). */
  toImage(clientX: number, clientY: number): { u: number; v: number } {
    const r = this.canvas.getBoundingClientRect();
    return { u: clientX - r.left - 0.5, v: clientY - r.top - 0.5 };
  }
}
