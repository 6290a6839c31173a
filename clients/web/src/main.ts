// The supervisor GUI: wires the world model, the 3D view, the robot, drawing, handles,
// panels and keys together, keeps the heartbeat going while this tab holds control, and
// exposes a small read-only hook for tests (window.__surrogate).
import { create } from "@bufbuild/protobuf";
import * as THREE from "three";
import { PixelRectSchema, SelectOp } from "./gen/surrogate/v1/affordance_pb";
import type { RgbdFrame } from "./gen/surrogate/v1/frames_pb";
import {
  AdjustAxisSchema,
  AdjustGraspSchema,
  ChooseGraspSchema,
  CommandRequestSchema,
  SelectionStepSchema,
  TaskPhase,
  type WorldState,
} from "./gen/surrogate/v1/session_pb";
import { CloudView, HighlightPoints, decodeCloud, type ColorMode } from "./cloud";
import { RectDrawing, type DrawnRect } from "./drawing";
import { Feed, SOFTWARE_RATE_HZ } from "./feed";
import { Handles, type HandleKind } from "./handles";
import type { HeartbeatConfig, HeartbeatReport } from "./heartbeat-worker";
import { bindKeys } from "./keys";
import { matrixOf, pbVec } from "./math";
import { Overlays, affOf, type Aff } from "./overlays";
import { Panels, simple } from "./panels";
import { RobotView } from "./robot";
import { Commander, calls, closingSession, codeName, clientId, errorText, session, type Action } from "./rpc";
import { SceneView } from "./scene";
import { WorldStore, allows, isTerminal, phaseName } from "./world";

// The planner stops the arm 250 ms after the last heartbeat; beat every 50 ms
// (docs/reliability.md, Heartbeat and controlled stop).
const HEARTBEAT_MS = 50;

const id = clientId();
const commander = new Commander(id);
const world = new WorldStore();
const canvas = document.getElementById("canvas") as HTMLCanvasElement;
const viewEl = document.getElementById("view")!;
const view = new SceneView(canvas);
const cloud = new CloudView();
view.scene.add(cloud.points);
const selectedHL = new HighlightPoints(0x38c6ff, 3, "selected points");
const segmentHL = new HighlightPoints(0xff8c1a, 3.5, "segment points");
view.scene.add(selectedHL.points, segmentHL.points);
const overlays = new Overlays();
view.scene.add(overlays.group);
const robot = new RobotView(view);
const handles = new Handles(view);
const drawing = new RectDrawing(viewEl);
const feed = new Feed();
if (view.software) feed.maxRateHz = SOFTWARE_RATE_HZ;

let state: WorldState | null = null;
let inControl = false;
let colorMode: ColorMode = "rgb";
let pointScale = 1.2;

function watchingText(): string {
  return state?.controller ? `watching — ${state.controller} has control` : "watching — nobody has control";
}

/** Sends one command; the message area shows the outcome. */
async function send(action: Action): Promise<boolean> {
  const o = await commander.send(action);
  return o.ok;
}

const panels = new Panels(id, {
  send: (a) => void send(a),
  fillManualFromSegment: () => {
    const centre = segmentHL.centroid() ?? selectedHL.centroid();
    const s = state;
    const g = s?.currentSuggestion !== undefined ? s.suggestions[s.currentSuggestion] : undefined;
    const normal = g?.normal ? new THREE.Vector3(g.normal.x, g.normal.y, g.normal.z) : undefined;
    return { centre, normal };
  },
});
commander.onOutcome = (o) => panels.message(o);
commander.onBusy = (n) => panels.busy(n);

// ---- the world model ----

world.onConnection((c) => {
  panels.connection(c);
  if (state) panels.update(state, c.connected);
  refreshHandles();
});

const prof: Record<string, number> = {};
function timed(name: string, f: () => void): void {
  const t0 = performance.now();
  f();
  prof[name] = Math.max(prof[name] ?? 0, performance.now() - t0);
}

world.onChange((s) => {
  state = s;
  inControl = s.controller === id;
  timed("panels", () => panels.update(s, world.connection.connected));
  timed("robot", () => robot.update(s));
  timed("overlays", () => overlays.update(s, handles.dragging ? handles.current() : affOf(s.affordance)));
  timed("handles", () => refreshHandles());
  updateFrozen(s);
  void updateHighlights(s);
  view.invalidate();
});

function refreshHandles(): void {
  const s = state;
  const on = !!s && inControl && world.connection.connected && s.adjustable;
  handles.show(s ? affOf(s.affordance) : null, on);
}

// ---- the cloud: live, or frozen on the selection's frame ----

let frozenWanted: bigint | null = null;
let frozenMissing = false;
let sensorSet = false;

function showFrame(f: RgbdFrame): void {
  const c = decodeCloud(f.cloud);
  const m = matrixOf(f.baseFromCamera);
  const info = f.cameraInfo;
  const pc = f.cloud;
  // The stride the service applied, from the organised cloud's width against the camera's.
  const stride = info?.width && pc && pc.height > 1 && pc.width > 0 ? info.width / pc.width : feed.stride;
  cloud.setSampling(stride, info?.k[0] ?? 525);
  cloud.show(c, f.frameId, m);
  if (!sensorSet && c.count > 0) {
    sensorSet = true;
    const k = f.cameraInfo?.k ?? [];
    const fy = k.length === 9 && k[4] > 0 ? k[4] : 525;
    const h = f.cameraInfo?.height || 480;
    // Orbit about the scene's middle distance.
    const zs: number[] = [];
    for (let i = 2; i < c.count * 3; i += 3 * 97) zs.push(c.positions[i]);
    zs.sort((a, b) => a - b);
    view.setSensor(m, fy, h, zs[Math.floor(zs.length / 2)] ?? 1);
  }
  view.invalidate();
  updateStats();
}

feed.onFrame = (f) => {
  if (frozenWanted === null || frozenMissing) timed("frame", () => showFrame(f));
  else updateStats();
};
feed.onStatus = (t) => panels.stats(t);

function updateStats(): void {
  const mode =
    frozenWanted !== null && !frozenMissing ? `frozen frame ${cloud.frameId}` : `live frame ${cloud.frameId}`;
  panels.stats(
    `${mode} · ${cloud.count.toLocaleString()} points · ${feed.rate().toFixed(1)} Hz · stride ${feed.stride}` +
      `${feed.backend ? ` · ${feed.backend}` : ""}${view.software ? " · software WebGL: few redraws" : ""}`,
  );
}

function updateFrozen(s: WorldState): void {
  const want = s.selectionId !== undefined && s.frameId !== undefined && s.frameFrozen ? s.frameId : null;
  if (want === frozenWanted) return;
  frozenWanted = want;
  frozenMissing = false;
  if (want === null) {
    panels.frozen(null);
    if (feed.latest) showFrame(feed.latest);
    return;
  }
  panels.frozen(`FROZEN (frame ${want})`);
  if (cloud.frameId !== want) void loadFrozen(want);
}

async function loadFrozen(frameId: bigint): Promise<void> {
  try {
    const f = await feed.get(frameId);
    if (frozenWanted !== frameId || !f) return;
    showFrame(f);
  } catch (e) {
    if (frozenWanted !== frameId) return;
    frozenMissing = true;
    panels.frozen(
      `FROZEN (frame ${frameId}) — ${codeName(e) === "NOT_FOUND" ? "it has left the frame ring: showing live" : errorText(e)}`,
    );
  }
}

// ---- highlights of the selection and the segment (base frame, from GetSelection) ----

let highlightKey = "";
let highlightSeq = 0;

async function updateHighlights(s: WorldState): Promise<void> {
  const key = [
    s.selectionId,
    s.selection.length,
    s.selectedPoints,
    s.currentSuggestion,
    s.segmentPoints,
    s.suggestions.length,
  ].join("|");
  applyHighlightStyle(s);
  if (key === highlightKey) return;
  highlightKey = key;
  const seq = ++highlightSeq;
  if (s.selectionId === undefined) {
    selectedHL.clear();
    segmentHL.clear();
    view.invalidate();
    return;
  }
  try {
    const r = await calls.run(() => session.getSelection({}));
    if (seq !== highlightSeq) return;
    selectedHL.show(decodeCloud(r.selectedInBase));
    segmentHL.show(decodeCloud(r.segmentInBase));
  } catch (e) {
    if (seq !== highlightSeq) return;
    selectedHL.clear();
    segmentHL.clear();
    if (codeName(e) !== "NOT_FOUND") console.warn("GetSelection:", errorText(e));
  }
  view.invalidate();
}

function applyHighlightStyle(s: WorldState | null): void {
  const frozen = !!s && s.frameFrozen;
  const seg = colorMode === "segment";
  selectedHL.points.visible = frozen;
  selectedHL.setOpacity(seg ? 0.85 : 0.35);
  segmentHL.setOpacity(frozen ? (seg ? 0.95 : 0.7) : 0.3);
  selectedHL.setSize(2 + pointScale * 1.5);
  segmentHL.setSize(2.5 + pointScale * 1.5);
}

// ---- drawing the rough rectangle ----

drawing.onStart = () => {
  view.orbit.enabled = false;
  handles.suspend(true);
};
drawing.onEnd = () => {
  view.orbit.enabled = true;
  handles.suspend(false);
};
drawing.onRect = (r) => void select(r);

async function select(r: DrawnRect): Promise<void> {
  const a = view.toImage(r.x0, r.y0);
  const b = view.toImage(r.x1, r.y1);
  const rect = create(PixelRectSchema, { uMin: a.u, vMin: a.v, uMax: b.u, vMax: b.v });
  const viewCamera = view.viewCamera(cloud.baseFromCamera);
  const s = state;
  // Ctrl alone: a new selection. On a selection in progress that is CLEAR, then ADD (on the
  // same frozen frame, the one on screen); after the end of a task the service starts over.
  if (r.replace && s && s.selection.length > 0 && !isTerminal(s.phase)) {
    const cleared = await send({ case: "select", value: create(SelectionStepSchema, { op: SelectOp.CLEAR }) });
    if (!cleared) return;
  }
  await send({ case: "select", value: create(SelectionStepSchema, { op: r.op, rect, view: viewCamera }) });
}

// ---- handles ----

handles.onDrag = (a: Aff) => {
  overlays.updateLive(a);
  view.invalidate();
};
handles.onRelease = (kind: HandleKind, a: Aff) => void adjust(kind, a);

async function adjust(kind: HandleKind, a: Aff): Promise<void> {
  const ok =
    kind === "axis"
      ? await send({
          case: "adjustAxis",
          value: create(AdjustAxisSchema, {
            axisPointInBase: pbVec(a.axisPoint),
            axisDirectionInBase: pbVec(a.axisDir),
          }),
        })
      : await send({
          case: "adjustGrasp",
          value: create(AdjustGraspSchema, { graspPointInBase: pbVec(a.grasp), forceDirectionInBase: pbVec(a.force) }),
        });
  if (!ok && state) {
    // Back to what the world model holds.
    refreshHandles();
    overlays.updateLive(affOf(state.affordance));
    view.invalidate();
  }
}

// ---- view tools ----

const strideSel = document.getElementById("stride") as HTMLSelectElement;
strideSel.addEventListener("change", () => {
  feed.setStride(Number(strideSel.value));
  if (frozenWanted !== null && !frozenMissing) void loadFrozen(frozenWanted);
});
const sizeInput = document.getElementById("point-size") as HTMLInputElement;
sizeInput.addEventListener("input", () => {
  pointScale = Number(sizeInput.value);
  cloud.setPointScale(pointScale);
  applyHighlightStyle(state);
  view.invalidate();
});
const colorSel = document.getElementById("color-mode") as HTMLSelectElement;
colorSel.addEventListener("change", () => {
  colorMode = colorSel.value as ColorMode;
  cloud.setMode(colorMode);
  applyHighlightStyle(state);
  view.invalidate();
});
document.getElementById("reset-view")!.addEventListener("click", () => view.resetView());
document.getElementById("handle-mode")!.addEventListener("click", () => toggleHandleMode());

function toggleHandleMode(): void {
  handles.setMode(handles.mode === "translate" ? "rotate" : "translate");
  panels.handleMode(handles.mode === "translate" ? "move" : "rotate");
}

// ---- keys ----

/** Choices sent but not yet seen in the world model (so quick presses step on from them). */
const pending: { grasp: number | null; hypothesis: number | null } = { grasp: null, hypothesis: null };
world.onChange((s) => {
  if (pending.grasp !== null && (s.chosenGrasp === pending.grasp || s.grasps.length === 0)) pending.grasp = null;
  if (pending.hypothesis !== null && (s.chosenHypothesis === pending.hypothesis || s.hypotheses.length === 0))
    pending.hypothesis = null;
});

function command(a: Action): void {
  if (!inControl) panels.localError(`${watchingText()}: the service will refuse this; take control first`);
  void send(a);
}

bindKeys({
  next: () => command(simple("next_suggestion")),
  previous: () => command(simple("previous_suggestion")),
  accept: () => command(simple("accept_segment")),
  fit: () => command(simple("fit")),
  hypothesis: () => {
    const s = state;
    if (!s || s.hypotheses.length === 0) return panels.localError("no joint hypotheses to choose from");
    const cur = pending.hypothesis ?? s.chosenHypothesis ?? -1;
    const i = (cur + 1) % s.hypotheses.length;
    pending.hypothesis = i;
    void send({ case: "chooseHypothesis", value: i }).then((ok) => ok || (pending.hypothesis = null));
  },
  grasp: (step: number) => {
    const s = state;
    if (!s || s.grasps.length === 0) return panels.localError("no grasp candidates to choose from");
    const n = s.grasps.length;
    const cur = pending.grasp ?? s.chosenGrasp ?? (step > 0 ? -1 : 0);
    const i = (((cur + step) % n) + n) % n;
    pending.grasp = i;
    void send({ case: "chooseGrasp", value: create(ChooseGraspSchema, { index: i }) }).then(
      (ok) => ok || (pending.grasp = null),
    );
  },
  robotPicks: () => command({ case: "chooseGrasp", value: create(ChooseGraspSchema, {}) }),
  planGrasps: () => command(simple("plan_grasps")),
  preview: () => command(simple("preview")),
  execute: () => command(simple("execute")),
  pauseResume: () => command(simple(state && allows(state, "resume") ? "resume" : "pause")),
  cancel: () => {
    if (drawing.active) return drawing.cancel();
    command(simple("cancel"));
  },
  handleMode: toggleHandleMode,
  resetView: () => view.resetView(),
  help: () => panels.toggleHelp(),
});

// ---- heartbeat while in control ----

let heartbeats = 0;
let heartbeatErrors = 0;
let heartbeatMaxGapMs = 0;
let heartbeatMaxRttMs = 0;
const heartbeatWorker = new Worker(new URL("heartbeat.js", location.href), { type: "module" });
heartbeatWorker.onmessage = (e: MessageEvent<HeartbeatReport>) => {
  const r = e.data;
  heartbeats = r.ok;
  heartbeatErrors = r.errors;
  heartbeatMaxGapMs = Math.max(heartbeatMaxGapMs, r.maxGapMs);
  heartbeatMaxRttMs = Math.max(heartbeatMaxRttMs, r.maxRttMs);
};
heartbeatWorker.onerror = (e) => console.error("heartbeat worker:", e.message);
let heartbeatActive = false;
function setHeartbeat(active: boolean): void {
  if (active === heartbeatActive) return;
  heartbeatActive = active;
  const config: HeartbeatConfig = { clientId: id, active, periodMs: HEARTBEAT_MS };
  heartbeatWorker.postMessage(config);
}
world.onChange((s) => setHeartbeat(s.controller === id));

// ---- control across reloads and closed tabs ----

// A closed tab gives control back (the service has no lease timeout, so a vanished holder
// would keep it); a reloaded tab (same client id) takes it back if it had it and nobody
// took it meanwhile. ReleaseControl is refused while the arm moves, which is as it should be.
const HAD_CONTROL = "surrogate.hadControl";
window.addEventListener("pagehide", () => {
  if (!inControl) return;
  sessionStorage.setItem(HAD_CONTROL, "1");
  void closingSession
    .command(
      create(CommandRequestSchema, { clientId: id, commandId: crypto.randomUUID(), action: simple("release_control") }),
    )
    .catch(() => {});
});
let retakeChecked = false;
world.onChange((s) => {
  if (retakeChecked) return;
  retakeChecked = true;
  if (sessionStorage.getItem(HAD_CONTROL) === "1") {
    sessionStorage.removeItem(HAD_CONTROL);
    if (!s.controller || s.controller === id) void send(simple("take_control"));
  }
});

// ---- other tabs of this browser ----

// Plain http allows 6 connections per origin and a tab holds 3 streams: a second tab of the
// same browser profile starves both. Tabs say hello to each other and warn.
const tabs = new Map<string, number>();
try {
  const channel = new BroadcastChannel("surrogate-gui");
  const hello = () => channel.postMessage({ id, at: Date.now() });
  channel.onmessage = (e: MessageEvent<{ id: string; at: number; bye?: boolean }>) => {
    if (e.data.bye) tabs.delete(e.data.id);
    else {
      if (!tabs.has(e.data.id)) hello();
      tabs.set(e.data.id, e.data.at);
    }
    refreshTabs();
  };
  hello();
  setInterval(() => {
    hello();
    for (const [k, at] of tabs) if (Date.now() - at > 6000) tabs.delete(k);
    refreshTabs();
  }, 2000);
  window.addEventListener("pagehide", () => channel.postMessage({ id, at: 0, bye: true }));
} catch {
  // no BroadcastChannel: no warning
}
function refreshTabs(): void {
  panels.otherTabs(tabs.size);
}

// ---- robot status ----

robot.onStatus = (st) => {
  panels.robot(st.text);
  document.body.dataset.robot = st.loaded ? "loaded" : "none";
};

// Main-thread stalls (for the heartbeat's sake), kept for the test hook.
const longTasks: Array<{ at: number; ms: number }> = [];
try {
  new PerformanceObserver((list) => {
    for (const e of list.getEntries()) {
      longTasks.push({ at: Math.round(e.startTime), ms: Math.round(e.duration) });
      if (longTasks.length > 50) longTasks.shift();
    }
  }).observe({ type: "longtask", buffered: true });
} catch {
  // not supported
}

// ---- the test hook (read-only: tests act through the mouse and keyboard) ----

function screen(p: THREE.Vector3): { x: number; y: number } | null {
  return view.project(p);
}

Object.assign(window, {
  __surrogate: {
    clientId: id,
    get hasState() {
      return state !== null;
    },
    get version() {
      return Number(state?.version ?? 0);
    },
    get phase() {
      return state ? (TaskPhase[state.phase] ?? "") : "";
    },
    get phaseText() {
      return state ? phaseName(state.phase) : "";
    },
    get connected() {
      return world.connection.connected;
    },
    get inControl() {
      return inControl;
    },
    get controller() {
      return state?.controller ?? "";
    },
    get pointsDrawn() {
      return cloud.count;
    },
    get frameShown() {
      return Number(cloud.frameId);
    },
    get frozen() {
      return frozenWanted !== null && !frozenMissing ? Number(frozenWanted) : null;
    },
    get framesReceived() {
      return feed.received;
    },
    get selectedHighlighted() {
      return selectedHL.count;
    },
    get segmentHighlighted() {
      return segmentHL.count;
    },
    get robotLoaded() {
      return robot.live !== null;
    },
    get jointStates() {
      return robot.jointStates;
    },
    get heartbeats() {
      return heartbeats;
    },
    get heartbeatErrors() {
      return heartbeatErrors;
    },
    /** Longest gap between two heartbeats sent, and longest round trip, since the last reset. */
    heartbeatTiming(reset = false) {
      const r = { maxGapMs: heartbeatMaxGapMs, maxRttMs: heartbeatMaxRttMs, ok: heartbeats, errors: heartbeatErrors };
      if (reset) heartbeatMaxGapMs = heartbeatMaxRttMs = 0;
      return r;
    },
    get commandsInFlight() {
      return commander.inFlight;
    },
    project(p: [number, number, number]) {
      return screen(new THREE.Vector3(p[0], p[1], p[2]));
    },
    /** Screen positions of the handles (null when hidden). */
    handles() {
      if (!handles.visible) return null;
      const a = handles.axisObject;
      const g = handles.graspObject;
      const axisDir = new THREE.Vector3(0, 0, 1).applyQuaternion(a.quaternion);
      return {
        mode: handles.mode,
        dragging: handles.dragging,
        axis: screen(a.position),
        axisTip: screen(a.position.clone().addScaledVector(axisDir, 0.1)),
        grasp: screen(g.position),
        axisPoint: a.position.toArray(),
        graspPoint: g.position.toArray(),
      };
    },
    profile(reset = false) {
      const r = { ...prof, render: view.renderMs };
      if (reset) {
        for (const k of Object.keys(prof)) delete prof[k];
        view.renderMs = 0;
      }
      return r;
    },
    longTasks(reset = false) {
      const r = longTasks.slice();
      if (reset) longTasks.length = 0;
      return r;
    },
    get softwareRendering() {
      return view.software;
    },
    get renders() {
      return view.renders;
    },
    get cameraPosition() {
      return view.camera.position.toArray();
    },
  },
});

// ---- go ----

panels.handleMode("move");
void world.run();
void feed.run();
void robot.run();
