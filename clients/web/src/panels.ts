// The plain-HTML panels: the command bar (autonomy, task commands, phase and progress,
// control), the banners, the task's lists (suggestions, hypotheses, grasps), the plan, the
// numeric affordance entry, the manual joint form, the messages and the event log.
import { create } from "@bufbuild/protobuf";
import {
  AdjustAxisSchema,
  AdjustGraspSchema,
  AffordanceSchema,
  AutonomyLevel,
  ChooseGraspSchema,
  EmptySchema,
  TaskPhase,
  type WorldState,
} from "./gen/surrogate/v1/session_pb";
import { JointKind } from "./gen/surrogate/v1/simulator_pb";
import { DEG, fmt, fmtVec, pbVec } from "./math";
import type { Action, CommandOutcome } from "./rpc";
import type { Connection } from "./world";
import { allows, changeKey, phaseName } from "./world";
import * as THREE from "three";

const $ = <T extends HTMLElement = HTMLElement>(id: string) => {
  const e = document.getElementById(id);
  if (!e) throw new Error(`#${id} missing`);
  return e as T;
};

export const empty = () => create(EmptySchema);

/** The Empty-bodied commands the buttons send, by their wire names. */
const SIMPLE: Record<string, Action> = {
  take_control: { case: "takeControl", value: empty() },
  release_control: { case: "releaseControl", value: empty() },
  next_suggestion: { case: "nextSuggestion", value: empty() },
  previous_suggestion: { case: "previousSuggestion", value: empty() },
  accept_segment: { case: "acceptSegment", value: empty() },
  fit: { case: "fit", value: empty() },
  plan_grasps: { case: "planGrasps", value: empty() },
  preview: { case: "preview", value: empty() },
  execute: { case: "execute", value: empty() },
  pause: { case: "pause", value: empty() },
  resume: { case: "resume", value: empty() },
  cancel: { case: "cancel", value: empty() },
  confirm_resume: { case: "confirmResume", value: empty() },
  new_task: { case: "newTask", value: empty() },
  stow_arm: { case: "stowArm", value: empty() },
};

export function simple(name: keyof typeof SIMPLE | string): Action {
  const a = SIMPLE[name];
  if (!a) throw new Error(`no command ${name}`);
  return { ...a, value: empty() } as Action;
}

export function parseVec3(s: string): THREE.Vector3 | null {
  const v = s
    .split(/[\s,;()]+/)
    .filter((x) => x.length > 0)
    .map(Number);
  return v.length === 3 && v.every(Number.isFinite) ? new THREE.Vector3(v[0], v[1], v[2]) : null;
}

function vecText(v: { x: number; y: number; z: number } | undefined, digits = 3): string {
  return v ? `${fmt(v.x, digits)}, ${fmt(v.y, digits)}, ${fmt(v.z, digits)}` : "";
}

export interface PanelCallbacks {
  send: (a: Action) => void;
  fillManualFromSegment: () => { centre?: THREE.Vector3; normal?: THREE.Vector3 };
}

export class Panels {
  private messages = $("messages");
  private filledFrom = "";
  inControl = false;

  constructor(
    readonly clientId: string,
    private readonly cb: PanelCallbacks,
  ) {
    $("client-id").textContent = clientId;
    document.querySelectorAll<HTMLButtonElement>("button[data-cmd]").forEach((b) => {
      b.addEventListener("click", () => cb.send(simple(b.dataset.cmd!)));
    });
    $<HTMLSelectElement>("autonomy").addEventListener("change", (e) => {
      const level = Number((e.target as HTMLSelectElement).value) as AutonomyLevel;
      cb.send({ case: "setAutonomy", value: level });
    });
    $("apply-axis").addEventListener("click", () => {
      const point = parseVec3($<HTMLInputElement>("adj-axis-point").value);
      const dir = parseVec3($<HTMLInputElement>("adj-axis-dir").value);
      if (!point || !dir) return this.localError("axis point and direction: three numbers each");
      cb.send({
        case: "adjustAxis",
        value: create(AdjustAxisSchema, { axisPointInBase: pbVec(point), axisDirectionInBase: pbVec(dir) }),
      });
    });
    $("apply-grasp").addEventListener("click", () => {
      const point = parseVec3($<HTMLInputElement>("adj-grasp").value);
      const force = parseVec3($<HTMLInputElement>("adj-force").value);
      if (!point || !force) return this.localError("grasp point and force: three numbers each");
      cb.send({
        case: "adjustGrasp",
        value: create(AdjustGraspSchema, { graspPointInBase: pbVec(point), forceDirectionInBase: pbVec(force) }),
      });
    });
    $("apply-goal").addEventListener("click", () => {
      const g = Number($<HTMLInputElement>("adj-goal").value);
      if (!Number.isFinite(g) || g === 0) return this.localError("goal: a non-zero number");
      cb.send({ case: "setGoal", value: g });
    });
    $("man-fill").addEventListener("click", () => {
      const { centre, normal } = cb.fillManualFromSegment();
      if (!centre) return this.localError("no segment or selection to fill from");
      $<HTMLInputElement>("man-grasp").value = vecText(centre);
      $<HTMLInputElement>("man-axis-point").value = vecText(centre);
      if (normal) $<HTMLInputElement>("man-force").value = vecText(normal.clone().negate());
    });
    $("man-apply").addEventListener("click", () => {
      const joint = Number($<HTMLSelectElement>("man-joint").value) as JointKind;
      const ap = parseVec3($<HTMLInputElement>("man-axis-point").value);
      const ad = parseVec3($<HTMLInputElement>("man-axis-dir").value);
      const gp = parseVec3($<HTMLInputElement>("man-grasp").value);
      const f = parseVec3($<HTMLInputElement>("man-force").value);
      const goal = Number($<HTMLInputElement>("man-goal").value);
      if (!ap || !ad || !gp || !f) return this.localError("the joint form needs three numbers in each vector");
      cb.send({
        case: "setAffordance",
        value: create(AffordanceSchema, {
          joint,
          axisPointInBase: pbVec(ap),
          axisDirectionInBase: pbVec(ad),
          graspPointInBase: pbVec(gp),
          forceDirectionInBase: pbVec(f),
          goal,
        }),
      });
    });
    $("help-toggle").addEventListener("click", () => this.toggleHelp());
    if (localStorage.getItem("surrogate.help") === "hidden") $("help").classList.add("hidden");
    // Buttons and menus give the focus back, so the keys keep working after a click.
    document.addEventListener("click", (e) => {
      const b = e.target instanceof Element ? e.target.closest("button") : null;
      b?.blur();
    });
    document.addEventListener("change", (e) => {
      if (
        e.target instanceof HTMLSelectElement ||
        (e.target instanceof HTMLInputElement && e.target.type === "range")
      ) {
        e.target.blur();
      }
    });
  }

  toggleHelp(): void {
    const hidden = $("help").classList.toggle("hidden");
    localStorage.setItem("surrogate.help", hidden ? "hidden" : "shown");
  }

  localError(text: string): void {
    this.message({ name: "input", ok: false, code: "INPUT", message: text });
  }

  /** One line in the message area; errors stay visible at the top. */
  message(o: CommandOutcome): void {
    const li = document.createElement("li");
    const time = new Date().toLocaleTimeString();
    if (o.ok) {
      li.className = "ok";
      const phase = o.response ? phaseName(o.response.phase) : "";
      li.textContent = `${time} ${o.name}${o.response?.duplicate ? " (duplicate)" : ""} → v${o.response?.version ?? "?"} ${phase}`;
    } else {
      li.className = "error";
      li.dataset.code = o.code ?? "";
      li.textContent = `${time} ${o.name}: ${o.code}: ${o.message}`;
    }
    this.messages.prepend(li);
    while (this.messages.children.length > 40) this.messages.lastChild?.remove();
    if (!o.ok) {
      document.body.dataset.lastError = o.code ?? "";
      document.body.dataset.lastErrorText = `${o.code}: ${o.message}`;
    }
  }

  busy(n: number): void {
    $("badge-busy").hidden = n === 0;
  }

  private countdown: ReturnType<typeof setInterval> | undefined;

  connection(c: Connection): void {
    clearInterval(this.countdown);
    if (!c.connected) this.countdown = setInterval(() => this.connectionBanner(c), 500);
    this.connectionBanner(c);
    this.refreshControls();
  }

  private connectionBanner(c: Connection): void {
    const el = $("conn");
    el.className = `pill ${c.connected ? "ok" : "bad"}`;
    el.dataset.state = c.connected ? "connected" : "disconnected";
    el.textContent = c.connected ? "connected" : "disconnected";
    document.body.dataset.connected = String(c.connected);
    const b = $("banner-connection");
    b.hidden = c.connected;
    if (!c.connected) {
      const secs = Math.max(0, Math.round((c.retryAt - Date.now()) / 100) / 10);
      b.textContent = `Connection to the service lost (${c.reason}). Reconnecting${secs > 0 ? ` in ${secs.toFixed(1)} s` : ""}… The controls are off until the world model is back.`;
    }
  }

  private last: WorldState | null = null;
  private connected = false;

  update(s: WorldState, connected: boolean): void {
    this.last = s;
    this.connected = connected;
    this.inControl = s.controller === this.clientId;
    const body = document.body.dataset;
    body.phase = TaskPhase[s.phase] ?? "";
    body.version = String(s.version);
    body.inControl = String(this.inControl);
    body.controller = s.controller;
    $("version").textContent = String(s.version);
    $("phase").textContent = phaseName(s.phase) + (s.stowing ? " · stowing the arm" : "");
    const sel = $<HTMLSelectElement>("autonomy");
    if (document.activeElement !== sel) sel.value = String(s.autonomy);

    // Control.
    const ct = $("control-text");
    ct.classList.toggle("mine", this.inControl);
    ct.textContent = this.inControl
      ? "you have control"
      : s.controller
        ? `${s.controller} has control`
        : "nobody has control";
    const watching = $("banner-watching");
    watching.hidden = this.inControl;
    watching.textContent = s.controller
      ? `watching — ${s.controller} has control`
      : "watching — nobody has control: Take control to command the robot";

    // Progress.
    const f = s.progress ? Math.min(Math.max(s.progress.fraction, 0), 1) : 0;
    $("progress-fill").style.width = `${(f * 100).toFixed(1)}%`;
    $("progress").dataset.fraction = f.toFixed(3);
    $("progress-text").textContent = s.progress ? `${(f * 100).toFixed(0)}% · ${fmt(s.progress.timeS, 1)} s` : "";

    // Heartbeat stop: the robot stopped itself; only Resume moves it again.
    const hb = $("banner-heartbeat");
    const stop = this.robotStop(s);
    const interrupted = s.phase === TaskPhase.INTERRUPTED;
    hb.hidden = !stop && !interrupted;
    if (stop)
      hb.textContent = `The robot stopped itself: ${stop}. It holds still until the supervisor presses Resume (or Cancel).`;
    else if (interrupted)
      hb.textContent =
        "The service restarted while the arm moved; the arm is stopped. Check the robot, then press Confirm after restart (the robot plans again from where the arm is) or Cancel.";
    $<HTMLButtonElement>("banner-heartbeat").dataset.reason = stop ?? "";

    // The task panel.
    $("selection-info").textContent =
      s.selectionId !== undefined
        ? `#${s.selectionId} on frame ${s.frameId ?? "?"}: ${s.selectedPoints} points, ${s.selection.length} rectangle${s.selection.length === 1 ? "" : "s"}`
        : s.selection.length > 0
          ? `${s.selection.length} rectangles (working…)`
          : "none";
    $("segment-info").textContent =
      s.segmentPoints !== undefined
        ? `accepted (${s.segmentPoints} points)`
        : s.currentSuggestion !== undefined
          ? `suggestion ${s.currentSuggestion} of ${s.suggestions.length}`
          : "–";

    this.lists(s);
    this.plan(s);
    this.adjustForm(s);
    this.events(s);
    this.refreshControls();
  }

  /** Why the robot stopped itself, if the task is paused by it (e.g. a lost heartbeat). */
  robotStop(s: WorldState): string | null {
    if (s.phase !== TaskPhase.PAUSED) return null;
    for (let i = s.events.length - 1; i >= 0; i--) {
      const t = s.events[i].text;
      if (t.startsWith("robot stopped")) return t.replace(/^robot stopped:\s*/, "");
      if (t === "paused" || t === "resumed") return null;
    }
    return null;
  }

  private listsKey = "";

  private lists(s: WorldState): void {
    const key = changeKey([
      s.suggestions,
      s.currentSuggestion,
      s.segmentPoints,
      s.hypotheses,
      s.chosenHypothesis,
      s.noModelReason,
      s.estimate,
      s.grasps,
      s.chosenGrasp,
      s.autonomy,
    ]);
    if (key === this.listsKey) return;
    this.listsKey = key;
    const sug = $("suggestions");
    sug.replaceChildren(
      ...s.suggestions.map((g, i) => {
        const li = document.createElement("li");
        li.className = i === s.currentSuggestion ? "current" : "";
        li.dataset.index = String(i);
        li.textContent = `${g.points} points · score ${fmt(g.score, 2)}${i === s.currentSuggestion ? (s.segmentPoints !== undefined ? "  ✔ accepted" : "  ◀ current") : ""}`;
        return li;
      }),
    );
    if (s.suggestions.length === 0)
      sug.innerHTML = `<li class="muted">${s.autonomy === AutonomyLevel.MANUAL ? "manual level: the selection is the segment" : "none yet"}</li>`;

    const hyp = $("hypotheses");
    hyp.replaceChildren(
      ...s.hypotheses.map((h, i) => {
        const li = document.createElement("li");
        li.className = i === s.chosenHypothesis ? "current" : "";
        li.dataset.index = String(i);
        const kind = h.affordance?.joint === JointKind.PRISMATIC ? "prismatic" : "revolute";
        const radius = h.radiusM > 0 ? ` · r ${fmt(h.radiusM * 100, 1)} cm` : "";
        li.textContent = `${kind} · score ${fmt(h.score, 2)} · ±${fmt(h.axisDirectionStdRad / DEG, 1)}°${radius} — ${h.description}`;
        li.title = "click to choose";
        li.addEventListener("click", () => this.cb.send({ case: "chooseHypothesis", value: i }));
        return li;
      }),
    );
    const nm = $("no-model");
    nm.hidden = !s.noModelReason;
    nm.textContent = s.noModelReason ? `No joint model: ${s.noModelReason}. Set it by hand below.` : "";
    const e = s.estimate;
    $("estimate").textContent = e
      ? `From the motion: ${e.className} (confidence ${fmt(e.confidence, 2)})${e.axisDifferenceRad !== undefined ? `, axis ${fmt(e.axisDifferenceRad / DEG, 1)}° from yours` : ""}`
      : "";

    const gr = $("grasps");
    gr.replaceChildren(
      ...s.grasps.map((g, i) => {
        const li = document.createElement("li");
        li.className = `${i === s.chosenGrasp ? "current" : ""} ${g.reachable ? "" : "unreachable"}`;
        li.dataset.index = String(i);
        const sw = document.createElement("span");
        sw.className = "swatch";
        sw.style.background = g.reachable
          ? new THREE.Color().setHSL(Math.min(Math.max(g.quality, 0), 1) * 0.33, 0.9, 0.5).getStyle()
          : "#6a6f76";
        li.append(
          sw,
          `q ${fmt(g.quality, 2)} · ${g.reachable ? "reachable" : `unreachable (${g.unreachableReason})`} — ${g.reason}`,
        );
        li.title = "click to choose";
        li.addEventListener("click", () =>
          this.cb.send({ case: "chooseGrasp", value: create(ChooseGraspSchema, { index: i }) }),
        );
        return li;
      }),
    );
    if (s.grasps.length === 0) gr.innerHTML = `<li class="muted">none yet</li>`;
    $("grasp-note").textContent =
      s.grasps.length > 0 && s.chosenGrasp === undefined
        ? "none chosen: g picks one, r lets the robot pick (it does at the approve level)"
        : "";
  }

  private plan(s: WorldState): void {
    const p = s.plan;
    $("plan-info").textContent = p
      ? `${p.waypoints} waypoints · ${fmt(p.durationS, 1)} s · ${fmt(p.reachableFraction * 100, 0)}% of the goal reachable · ghost arm plays it`
      : "no plan";
  }

  private adjustForm(s: WorldState): void {
    const a = s.affordance;
    const key = a
      ? changeKey([
          a.axisPointInBase,
          a.axisDirectionInBase,
          a.graspPointInBase,
          a.forceDirectionInBase,
          a.goal,
          a.joint,
        ])
      : "";
    $("adj-joint").textContent = a ? (a.joint === JointKind.PRISMATIC ? "prismatic" : "revolute") : "–";
    $("goal-unit").textContent = a?.joint === JointKind.PRISMATIC ? "m" : "rad";
    if (key === this.filledFrom) return;
    this.filledFrom = key;
    const set = (id: string, v: string) => {
      const el = $<HTMLInputElement>(id);
      if (document.activeElement !== el) el.value = v;
    };
    set("adj-axis-point", vecText(a?.axisPointInBase));
    set("adj-axis-dir", vecText(a?.axisDirectionInBase));
    set("adj-grasp", vecText(a?.graspPointInBase));
    set("adj-force", vecText(a?.forceDirectionInBase));
    set("adj-goal", a ? fmt(a.goal, 3) : "");
  }

  private events(s: WorldState): void {
    const ul = $("events");
    const items = s.events
      .slice(-80)
      .reverse()
      .map((e) => {
        const li = document.createElement("li");
        const v = document.createElement("span");
        v.className = "v";
        v.textContent = `v${e.version}`;
        li.append(v, e.text);
        return li;
      });
    ul.replaceChildren(...items);
  }

  /** Enables what the supervisor may do now. */
  refreshControls(): void {
    const s = this.last;
    const ok = this.connected && !!s;
    const mine = ok && this.inControl;
    document
      .querySelectorAll<HTMLButtonElement | HTMLInputElement | HTMLSelectElement>(".needs-control")
      .forEach((el) => {
        const cmd = el.dataset.cmd;
        el.disabled = !mine || (cmd !== undefined && !!s && !allows(s, cmd));
      });
    const confirm = document.querySelector<HTMLButtonElement>('button[data-cmd="confirm_resume"]')!;
    confirm.hidden = s?.phase !== TaskPhase.INTERRUPTED;
    $<HTMLButtonElement>("take-control").disabled = !ok || this.inControl;
    $<HTMLButtonElement>("release-control").disabled = !mine;
    const adjustable = !!s && s.adjustable;
    for (const id of [
      "adj-axis-point",
      "adj-axis-dir",
      "adj-grasp",
      "adj-force",
      "adj-goal",
      "apply-axis",
      "apply-grasp",
      "apply-goal",
    ]) {
      ($(id) as HTMLInputElement).disabled = !mine || !adjustable;
    }
  }

  otherTabs(n: number): void {
    const b = $("banner-tabs");
    b.hidden = n === 0;
    b.textContent =
      `${n} other Surrogate tab${n === 1 ? " is" : "s are"} open in this browser. Over plain http a browser ` +
      "keeps 6 connections to the service and each tab streams on 3: use one tab per browser profile, " +
      "or views stall.";
  }

  robot(text: string): void {
    $("robot-info").textContent = text;
  }

  stats(text: string): void {
    $("stats").textContent = text;
  }

  frozen(text: string | null): void {
    const f = $("badge-frozen");
    f.hidden = text === null;
    f.textContent = text ?? "";
    $("badge-live").hidden = text !== null;
  }

  handleMode(label: string): void {
    $("handle-mode").innerHTML = `Handles: ${label} <kbd>t</kbd>`;
  }
}

export { fmtVec };
