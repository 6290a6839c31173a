// The robot: SessionService.WatchRobot (the planner's robot with its URDF, then the arm's
// joint states) drawn live, and the plan: the tool's path as a line and a ghost arm that
// plays the planned joint path in a loop.
import * as THREE from "three";
import type { GetRobotResponse } from "./gen/surrogate/v1/planner_pb";
import { TaskPhase, type WorldState } from "./gen/surrogate/v1/session_pb";
import { codeName, errorText, session, sleep } from "./rpc";
import type { SceneView } from "./scene";
import { RobotModel, parseUrdf } from "./urdf";
import { vec } from "./math";

export interface RobotStatus {
  loaded: boolean;
  text: string;
}

export class RobotView {
  robot: GetRobotResponse | null = null;
  live: RobotModel | null = null;
  ghost: RobotModel | null = null;
  /** The arm's latest measured positions (chain order) and when they came. */
  positions: number[] = [];
  jointStates = 0;
  status: RobotStatus = { loaded: false, text: "robot: connecting" };
  onStatus: (s: RobotStatus) => void = () => {};
  private toolPath: THREE.Line;
  private path: number[][] = [];
  private pathDuration = 0;
  private ghostPlaying = false;
  private ghostStart = 0;
  private lastGhostFrame = 0;

  constructor(private readonly view: SceneView) {
    this.toolPath = new THREE.Line(
      new THREE.BufferGeometry(),
      new THREE.LineBasicMaterial({ color: 0xffd23f, depthTest: false, transparent: true }),
    );
    this.toolPath.renderOrder = 6;
    this.toolPath.name = "tool path";
    this.toolPath.visible = false;
    view.scene.add(this.toolPath);
    view.onFrame.push((now) => this.animateGhost(now));
  }

  private setStatus(loaded: boolean, text: string): void {
    this.status = { loaded, text };
    this.onStatus(this.status);
  }

  async run(): Promise<never> {
    let backoff = 1000;
    for (;;) {
      try {
        for await (const u of session.watchRobot({ maxRateHz: 20 })) {
          backoff = 1000;
          if (u.kind.case === "robot") this.load(u.kind.value);
          else if (u.kind.case === "jointStates") {
            const js = u.kind.value;
            const moved = js.positions.some(
              (q, i) => Math.abs(q - (this.positions[i] ?? NaN)) > 1e-5 || !(i in this.positions),
            );
            this.positions = js.positions.slice();
            this.jointStates++;
            if (this.live && moved) {
              this.live.setAll(js.names, js.positions);
              this.view.invalidate();
            }
          }
        }
        this.setStatus(false, "no robot (the robot stream ended)");
      } catch (e) {
        const code = codeName(e);
        const what =
          code === "UNAVAILABLE"
            ? "no robot (no planner)"
            : /fetch|network/i.test(errorText(e))
              ? "no robot (connection lost)"
              : `no robot (${code}: ${errorText(e)})`;
        this.setStatus(false, what);
        console.info("WatchRobot:", errorText(e));
      }
      await sleep(backoff);
      backoff = Math.min(backoff * 2, 10000);
    }
  }

  private load(r: GetRobotResponse): void {
    if (this.live) this.view.scene.remove(this.live.object);
    if (this.ghost) this.view.scene.remove(this.ghost.object);
    this.robot = r;
    let urdf;
    try {
      urdf = parseUrdf(r.urdfXml);
    } catch (e) {
      this.setStatus(false, `no robot (URDF: ${errorText(e)})`);
      return;
    }
    const liveMat = new THREE.MeshStandardMaterial({
      color: 0xb8bec6,
      roughness: 0.7,
      transparent: true,
      opacity: 0.42,
      depthWrite: false,
    });
    const ghostMat = new THREE.MeshStandardMaterial({
      color: 0x4fd1ff,
      emissive: 0x0b4a66,
      roughness: 0.5,
      transparent: true,
      opacity: 0.3,
      depthWrite: false,
    });
    const chain = r.joints.map((j) => j.name);
    this.live = new RobotModel(urdf, liveMat, r.baseLink);
    this.live.object.name = "robot";
    this.ghost = new RobotModel(urdf, ghostMat, r.baseLink, RobotModel.linksBelow(urdf, chain));
    this.ghost.object.name = "robot ghost";
    this.ghost.object.visible = false;
    for (const m of [this.live, this.ghost]) {
      for (const h of r.heldJoints) m.set(h.name, h.position);
      m.setAll(chain, r.currentPositions);
      this.view.scene.add(m.object);
    }
    this.positions = r.currentPositions.slice();
    this.setStatus(true, `robot: ${r.robotName}, ${r.joints.length} joints from ${r.baseLink} to ${r.tipLink}`);
    this.view.invalidate();
  }

  /** The plan of the world model: tool path line and the ghost's joint path. */
  update(s: WorldState): void {
    const plan = s.plan;
    const pts = plan?.toolPathInBase.map(vec) ?? [];
    this.toolPath.visible = pts.length > 1;
    if (pts.length > 1) this.toolPath.geometry.setFromPoints(pts);
    this.path = plan ? plan.jointPath.map((w) => w.positions) : [];
    this.pathDuration = plan?.durationS ?? 0;
    // Before the motion only: once it starts, the live arm is the one to watch.
    const show = this.path.length > 1 && !!this.ghost && s.phase <= TaskPhase.PREVIEWED;
    if (this.ghost) this.ghost.object.visible = show;
    if (show && !this.ghostPlaying) {
      this.ghostStart = performance.now();
      this.ghostPlaying = true;
    } else if (!show) {
      this.ghostPlaying = false;
    }
    this.view.invalidate();
  }

  private animateGhost(now: number): void {
    if (!this.ghostPlaying || !this.ghost || !this.robot || this.path.length < 2) return;
    // 12 frames a second is plenty, and leaves the CPU to the robot's side.
    if (now - this.lastGhostFrame < 80) return;
    this.lastGhostFrame = now;
    // Real time, but at least 3 s and at most 10 s a loop, with a pause at the end.
    const loop = Math.min(Math.max(this.pathDuration, 3), 10) * 1000;
    const t = (Math.max(now - this.ghostStart, 0) % (loop + 800)) / loop;
    const f = Math.min(t, 1) * (this.path.length - 1);
    const i = Math.floor(f);
    const a = this.path[i];
    const b = this.path[Math.min(i + 1, this.path.length - 1)];
    const w = f - i;
    const q = a.map((v, k) => v + (b[k] - v) * w);
    this.ghost.setAll(
      this.robot.joints.map((j) => j.name),
      q,
    );
    this.view.invalidate();
  }
}
