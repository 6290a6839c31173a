// Node-side helpers for the GUI tests (bundled to dist-node/helper.mjs by build.sh): the
// same generated gRPC-web clients as the page, a world-model watcher, the robot's joint
// states, and where a busy-box part is in the base frame (from the simulator's labels).
import { createClient } from "@connectrpc/connect";
import { createGrpcWebTransport } from "@connectrpc/connect-web";
import { FrameContent, FrameService } from "../gen/surrogate/v1/frames_pb";
import { SelectOp } from "../gen/surrogate/v1/affordance_pb";
import { randomUUID } from "node:crypto";
import { create } from "@bufbuild/protobuf";
import {
  AutonomyLevel,
  CommandRequestSchema,
  EmptySchema,
  SessionService,
  TaskPhase,
  type CommandRequest,
  type WorldState,
} from "../gen/surrogate/v1/session_pb";
import { SimulatorService, JointKind } from "../gen/surrogate/v1/simulator_pb";
import type { Image, Transform } from "../gen/surrogate/v1/sensor_pb";

export { AutonomyLevel, FrameContent, JointKind, SelectOp, TaskPhase };

export function clients(baseUrl: string) {
  const transport = createGrpcWebTransport({ baseUrl });
  return {
    session: createClient(SessionService, transport),
    frames: createClient(FrameService, transport),
    sim: createClient(SimulatorService, transport),
  };
}

export type Clients = ReturnType<typeof clients>;

const sleep = (ms: number) => new Promise<void>((r) => setTimeout(r, ms));

/** The latest world state, from a Watch stream of its own. */
export class WorldWatcher {
  state: WorldState | null = null;
  private abort = new AbortController();
  private waiters = new Set<() => void>();

  constructor(private readonly c: Clients) {
    void this.run();
  }

  private async run(): Promise<void> {
    while (!this.abort.signal.aborted) {
      try {
        for await (const ev of this.c.session.watch({}, { signal: this.abort.signal })) {
          const s =
            ev.kind.case === "snapshot" ? ev.kind.value : ev.kind.case === "change" ? ev.kind.value.state : undefined;
          if (s) {
            this.state = s;
            for (const w of this.waiters) w();
          }
        }
      } catch {
        // reconnect below
      }
      if (!this.abort.signal.aborted) await sleep(200);
    }
  }

  /** Resolves with the first state satisfying `pred` (rejects after `timeoutMs`, saying `what`). */
  waitFor(pred: (s: WorldState) => boolean, timeoutMs: number, what: string): Promise<WorldState> {
    return new Promise((resolve, reject) => {
      const check = () => {
        if (this.state && pred(this.state)) {
          cleanup();
          resolve(this.state);
        }
      };
      const timer = setTimeout(() => {
        cleanup();
        const s = this.state;
        // Progress lines would crowd out what happened (a stop, a refusal).
        const events = s?.events.filter((e) => !e.text.startsWith("progress ")) ?? [];
        const last = events
          .slice(-6)
          .map((e) => e.text)
          .join(" | ");
        reject(
          new Error(
            `timed out after ${timeoutMs} ms waiting for ${what} (phase ${s ? TaskPhase[s.phase] : "?"}, v${s?.version}; last events: ${last})`,
          ),
        );
      }, timeoutMs);
      const cleanup = () => {
        clearTimeout(timer);
        this.waiters.delete(check);
      };
      this.waiters.add(check);
      check();
    });
  }

  close(): void {
    this.abort.abort();
  }
}

/** The arm's measured joint positions, from SessionService.WatchRobot. */
export class JointWatcher {
  samples: Array<{ t: number; positions: number[] }> = [];
  robotName = "";
  private abort = new AbortController();
  error = "";

  constructor(c: Clients) {
    void (async () => {
      try {
        for await (const u of c.session.watchRobot({ maxRateHz: 50 }, { signal: this.abort.signal })) {
          if (u.kind.case === "robot") this.robotName = u.kind.value.robotName;
          else if (u.kind.case === "jointStates") {
            this.samples.push({ t: Date.now(), positions: u.kind.value.positions.slice() });
            if (this.samples.length > 2000) this.samples.splice(0, 1000);
          }
        }
      } catch (e) {
        this.error = String(e);
      }
    })();
  }

  /** The largest change of any joint over the last `ms` milliseconds (radians or metres). */
  movedOver(ms: number): number {
    const now = Date.now();
    const recent = this.samples.filter((s) => s.t >= now - ms);
    if (recent.length < 2) return NaN;
    let most = 0;
    for (let j = 0; j < recent[0].positions.length; j++) {
      const v = recent.map((s) => s.positions[j]);
      most = Math.max(most, Math.max(...v) - Math.min(...v));
    }
    return most;
  }

  close(): void {
    this.abort.abort();
  }
}

function mono16(img: Image): Uint16Array {
  const out = new Uint16Array(img.width * img.height);
  const dv = new DataView(img.data.buffer, img.data.byteOffset, img.data.byteLength);
  for (let v = 0; v < img.height; v++) {
    for (let u = 0; u < img.width; u++) out[v * img.width + u] = dv.getUint16(v * img.step + 2 * u, !img.isBigendian);
  }
  return out;
}

function depthMetres(img: Image): Float32Array {
  const out = new Float32Array(img.width * img.height);
  const dv = new DataView(img.data.buffer, img.data.byteOffset, img.data.byteLength);
  const le = !img.isBigendian;
  for (let v = 0; v < img.height; v++) {
    for (let u = 0; u < img.width; u++) {
      const i = v * img.width + u;
      if (img.encoding === "16UC1") {
        const mm = dv.getUint16(v * img.step + 2 * u, le);
        out[i] = mm === 0 ? NaN : mm / 1000;
      } else {
        out[i] = dv.getFloat32(v * img.step + 4 * u, le);
      }
    }
  }
  return out;
}

function applyTransform(t: Transform | undefined, p: [number, number, number]): [number, number, number] {
  const q = t?.rotation ?? { x: 0, y: 0, z: 0, w: 1 };
  const tr = t?.translation ?? { x: 0, y: 0, z: 0 };
  const [x, y, z] = p;
  // v' = v + 2 w (q x v) + 2 q x (q x v)
  const cx = q.y * z - q.z * y;
  const cy = q.z * x - q.x * z;
  const cz = q.x * y - q.y * x;
  const ccx = q.y * cz - q.z * cy;
  const ccy = q.z * cx - q.x * cz;
  const ccz = q.x * cy - q.y * cx;
  return [x + 2 * (q.w * cx + ccx) + tr.x, y + 2 * (q.w * cy + ccy) + tr.y, z + 2 * (q.w * cz + ccz) + tr.z];
}

export interface PartPoints {
  /** Base-frame points of the part (subsampled to at most `max`). */
  points: Array<[number, number, number]>;
  /** The part's box in the sensor image, pixels. */
  box: { u0: number; v0: number; u1: number; v1: number };
  labels: number[];
  frameId: bigint;
}

/**
 * The visible points of a mechanism's parts (by default its planar graspable ones), from
 * the latest frame's depth and ground-truth labels, in the base frame.
 */
export async function partPoints(
  c: Clients,
  mechanism: string,
  opts: { parts?: string[]; max?: number } = {},
): Promise<PartPoints> {
  const scene = await c.sim.getScene({});
  const labels = scene.labels
    .filter((l) => l.mechanism === mechanism && (opts.parts ? opts.parts.includes(l.part) : l.planarGraspable))
    .map((l) => l.id);
  if (labels.length === 0) throw new Error(`no labels for ${mechanism} ${opts.parts ?? "(graspable)"}`);
  const view = { content: FrameContent.IMAGES, includeLabels: true };
  const r = await c.frames.getFrame({ frameId: 0n, view });
  const f = r.frame!;
  const lab = mono16(f.labels!);
  const depth = depthMetres(f.depth!);
  const k = f.cameraInfo!.k;
  const [fx, cx, fy, cy] = [k[0], k[2], k[4], k[5]];
  const w = f.depth!.width;
  const h = f.depth!.height;
  const all: Array<[number, number, number]> = [];
  const box = { u0: w, v0: h, u1: -1, v1: -1 };
  const set = new Set(labels);
  for (let v = 0; v < h; v++) {
    for (let u = 0; u < w; u++) {
      const i = v * w + u;
      if (!set.has(lab[i])) continue;
      box.u0 = Math.min(box.u0, u);
      box.v0 = Math.min(box.v0, v);
      box.u1 = Math.max(box.u1, u);
      box.v1 = Math.max(box.v1, v);
      const z = depth[i];
      if (!(z > 0 && Number.isFinite(z))) continue;
      all.push(applyTransform(f.baseFromCamera, [((u - cx) * z) / fx, ((v - cy) * z) / fy, z]));
    }
  }
  const max = opts.max ?? 400;
  const step = Math.max(1, Math.ceil(all.length / max));
  return { points: all.filter((_, i) => i % step === 0), box, labels, frameId: f.frameId };
}

/** Where a mechanism's moving part is now (the simulator's truth). */
export async function mechanism(c: Clients, name: string) {
  const scene = await c.sim.getScene({});
  const m = scene.mechanisms.find((x) => x.name === name);
  if (!m) throw new Error(`no mechanism ${name}`);
  return m;
}

/**
 * Sends one command as `clientId` (test setup: e.g. releasing control a closed page kept;
 * the service identifies clients by the id they send).
 */
export async function commandAs(c: Clients, clientId: string, action: CommandRequest["action"]) {
  return c.session.command(create(CommandRequestSchema, { clientId, commandId: randomUUID(), action }));
}

/** Releases whoever holds control, cancelling a motion first (test setup). */
export async function releaseAll(c: Clients, w: WorldWatcher): Promise<void> {
  const s = await w.waitFor(() => true, 10000, "a world state");
  if (!s.controller) return;
  if (s.phase === TaskPhase.EXECUTING || s.phase === TaskPhase.PAUSED) {
    await commandAs(c, s.controller, { case: "cancel", value: create(EmptySchema) });
  }
  await commandAs(c, s.controller, { case: "releaseControl", value: create(EmptySchema) });
}
