// The supervisor GUI in headless Chromium against a running service (SURROGATE_URL; the
// tasks layout with a planner). The tests act through the mouse and the keyboard only and
// check what they did in the service's world model (and the planner's arm, through
// WatchRobot), with Node-side clients of their own. They run in order on one world model.
import assert from "node:assert/strict";
import { after, before, test } from "node:test";
import {
  JointWatcher,
  TaskPhase,
  URL,
  WorldWatcher,
  clients,
  launch,
  openGui,
  partPoints,
  releaseAll,
  shot,
} from "./lib.mjs";

const c = clients(URL);
let ww;
let jw;
let browser;
let gui;

/** The page has caught up with the world model's version `v`. */
const pageAt = (page, v) => page.waitForFunction((v) => window.__surrogate.version >= v, Number(v), { timeout: 10000 });

/** Waits for the world model, then for the page to show that version. */
async function world(pred, ms, what, page = gui.page) {
  const s = await ww.waitFor(pred, ms, what);
  await pageAt(page, s.version);
  return s;
}

const phase = (p) => (s) => s.phase === p;

/**
 * Clicks a command button once it is enabled. When it stays disabled, the error says what the
 * page believed (phase, control, connection, its console errors) and what the service's world
 * model says, so that a failure far from here can be read from the log alone.
 */
async function press(page, cmd, ms = 30000, errors = gui.errors) {
  const button = `button[data-cmd="${cmd}"]`;
  try {
    await page.waitForSelector(`${button}:not([disabled])`, { timeout: ms });
  } catch (e) {
    const seen = await page.evaluate(() => ({
      ...document.body.dataset,
      commandsInFlight: window.__surrogate.commandsInFlight,
    }));
    const w = ww.state;
    const events = w.events.slice(-6).map((x) => `v${x.version} ${x.text}`);
    throw new Error(
      `${cmd} stayed disabled for ${ms} ms: the page saw ${JSON.stringify(seen)}; ` +
        `the service is at v${w.version}, phase ${TaskPhase[w.phase]}, controller ${w.controller}, ` +
        `last events ${JSON.stringify(events)}; page errors ${JSON.stringify(errors.slice(-5))}`,
    );
  }
  await page.click(button);
}

/** A rough rectangle (1.5x the part's box on screen) around a mechanism's graspable part. */
async function roughRect(page, mechanism) {
  const part = await partPoints(c, mechanism);
  const px = await page.evaluate((pts) => pts.map((p) => window.__surrogate.project(p)).filter(Boolean), part.points);
  assert.ok(px.length > 20, `the ${mechanism} is on screen`);
  const xs = px.map((p) => p.x);
  const ys = px.map((p) => p.y);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const [cx, cy, hw, hh] = [(x0 + x1) / 2, (y0 + y1) / 2, ((x1 - x0) * 1.5) / 2 + 4, ((y1 - y0) * 1.5) / 2 + 4];
  const centroid = part.points.reduce((a, p) => a.map((v, i) => v + p[i] / part.points.length), [0, 0, 0]);
  return { x0: cx - hw, y0: cy - hh, x1: cx + hw, y1: cy + hh, centroid };
}

async function ctrlDrag(page, r, modifiers = []) {
  for (const m of ["Control", ...modifiers]) await page.keyboard.down(m);
  await page.mouse.move(r.x0, r.y0);
  await page.mouse.down();
  await page.mouse.move((r.x0 + r.x1) / 2, (r.y0 + r.y1) / 2, { steps: 4 });
  await page.mouse.move(r.x1, r.y1, { steps: 4 });
  await page.mouse.up();
  for (const m of [...modifiers, "Control"].reverse()) await page.keyboard.up(m);
}

const dist = (a, b) => Math.hypot(a.x - b[0], a.y - b[1], a.z - b[2]);

/** The page holds control, with a fresh task at the given level (through the GUI). */
async function freshTask(level) {
  const { page } = gui;
  if (!(await page.evaluate(() => window.__surrogate.inControl))) {
    await page.click("#take-control");
    await world((s) => s.controller === gui.clientId, 10000, "control");
  }
  if (ww.state.phase !== TaskPhase.IDLE) {
    await press(page, "new_task");
    await world(phase(TaskPhase.IDLE), 10000, "a new task");
  }
  if (ww.state.autonomy !== level) {
    await page.selectOption("#autonomy", String(level));
    await world((s) => s.autonomy === level, 10000, "the autonomy level");
  }
  // Live again: the next rectangle goes on the newest frame, the one on screen.
  await page.waitForFunction(() => window.__surrogate.frozen === null, null, { timeout: 10000 });
  const shown = await page.evaluate(() => window.__surrogate.frameShown);
  await page.waitForFunction((f) => window.__surrogate.frameShown > f, shown, { timeout: 15000 });
}

before(async () => {
  ww = new WorldWatcher(c);
  jw = new JointWatcher(c);
  // Whoever a previous run left in control lets go (a fresh service has nobody).
  await releaseAll(c, ww);
  browser = await launch();
  gui = await openGui(browser);
  gui.clientId = await gui.page.evaluate(() => window.__surrogate.clientId);
});

/** Resolves with `p`, or gives up after `ms` (teardown must not hang the suite). */
const within = (p, ms) => Promise.race([p, new Promise((r) => setTimeout(r, ms))]);

after(async () => {
  try {
    if (gui && (await gui.page.evaluate(() => window.__surrogate.inControl))) {
      await gui.page.click("#release-control", { timeout: 5000 });
      await ww.waitFor((s) => s.controller === "", 5000, "release");
    }
  } catch {
    // best effort: a later run releases whoever is left in control
  }
  await within(browser?.close(), 10000);
  ww?.close();
  jw?.close();
  // Node's fetch (undici) keeps an aborted server stream's socket to drain it, until its
  // 300 s body timeout (the Watch stream is quiet and never ends): do not wait for that.
  setTimeout(() => process.exit(), 1500).unref();
});

test("a: the canvas renders the live cloud", { timeout: 60000 }, async () => {
  const { page } = gui;
  await page.waitForFunction(() => window.__surrogate.pointsDrawn > 10000, null, { timeout: 45000 });
  const r0 = await page.evaluate(() => window.__surrogate.renders);
  await page.waitForFunction((r) => window.__surrogate.renders > r, r0, { timeout: 10000 });
  const pixels = await page.evaluate(() => {
    const gl = document.getElementById("canvas");
    const c2 = document.createElement("canvas");
    c2.width = gl.width;
    c2.height = gl.height;
    const ctx = c2.getContext("2d");
    ctx.drawImage(gl, 0, 0);
    const d = ctx.getImageData(0, 0, c2.width, c2.height).data;
    let lit = 0;
    const colours = new Set();
    for (let i = 0; i < d.length; i += 4 * 7) {
      const [r, g, b] = [d[i], d[i + 1], d[i + 2]];
      // The background is #15191e.
      if (Math.abs(r - 0x15) + Math.abs(g - 0x19) + Math.abs(b - 0x1e) > 24) lit++;
      colours.add(((r >> 4) << 8) | ((g >> 4) << 4) | (b >> 4));
    }
    return { share: lit / (d.length / (4 * 7)), colours: colours.size };
  });
  await shot(page, "a-cloud");
  assert.ok(pixels.share > 0.4, `non-background share ${pixels.share.toFixed(2)}`);
  assert.ok(pixels.colours > 60, `${pixels.colours} distinct colours`);
  // The points drawn are a frame the service has, and the page's world model is the service's.
  const shown = BigInt(await page.evaluate(() => window.__surrogate.frameShown));
  const src = await c.frames.getFrameSource({});
  assert.ok(shown > 0n && shown <= src.latestFrameId, `frame ${shown} of ${src.latestFrameId}`);
  const s = await ww.waitFor(() => true, 5000, "a state");
  await pageAt(page, s.version);
  assert.equal(await page.evaluate(() => window.__surrogate.robotLoaded), true, "the robot is drawn");
});

let lever;

test("b: a Ctrl-rectangle makes a selection with suggestions", { timeout: 60000 }, async () => {
  const { page } = gui;
  await freshTask(2); // suggest: the robot proposes segments, the supervisor picks
  // Orbit away from the sensor's pose first (a plain drag), so the rectangle is drawn in a
  // view of the GUI's own: the service must use the step's view, not the sensor's image.
  const box = await page.locator("#canvas").boundingBox();
  const camBefore = await page.evaluate(() => window.__surrogate.cameraPosition);
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width / 2 + 90, box.y + box.height / 2 + 25, { steps: 6 });
  await page.mouse.up();
  const camAfter = await page.evaluate(() => window.__surrogate.cameraPosition);
  assert.ok(Math.hypot(...camAfter.map((v, i) => v - camBefore[i])) > 0.05, "the drag orbited the view");
  lever = await roughRect(page, "lever");
  await ctrlDrag(page, lever);
  const s = await world((s) => s.suggestions.length > 0, 30000, "suggestions");
  assert.ok(s.selectionId !== undefined, "selection id");
  assert.ok(s.selectedPoints > 0, "selected points");
  assert.equal(s.selection.length, 1);
  const step = s.selection[0];
  const size = await page.evaluate(() => {
    const c = document.getElementById("canvas");
    return [Math.round(c.clientWidth), Math.round(c.clientHeight)];
  });
  assert.ok(step.view?.cameraInfo, "the step carries the GUI's view");
  assert.deepEqual([step.view.cameraInfo.width, step.view.cameraInfo.height], size);
  assert.ok(step.view.viewFromCamera?.rotation, "view_from_camera");
  const q = step.view.viewFromCamera.rotation;
  assert.ok(Math.abs(q.w) < 0.9999, "the view is not the sensor's");
  // The selection is the lever, and the GUI shows it frozen and highlighted.
  const sel = await c.session.getSelection({});
  assert.equal(sel.selectionId, s.selectionId);
  await page.waitForFunction((f) => window.__surrogate.frozen === f, Number(s.frameId), { timeout: 10000 });
  await page.waitForFunction(() => window.__surrogate.selectedHighlighted > 0, null, { timeout: 10000 });
  const badge = await page.textContent("#badge-frozen");
  assert.match(badge, new RegExp(`FROZEN \\(frame ${s.frameId}\\)`));
  const nearest = Math.min(...s.suggestions.map((g) => dist(g.centroid, lever.centroid)));
  assert.ok(nearest < 0.06, `a suggestion within ${nearest.toFixed(3)} m of the lever handle`);
  await page.waitForTimeout(600);
  await shot(page, "b-selection");
});

test("c: n and p step through the suggestions", { timeout: 30000 }, async () => {
  const { page } = gui;
  const s0 = ww.state;
  assert.ok(s0.suggestions.length >= 2, `${s0.suggestions.length} suggestions`);
  const first = s0.currentSuggestion;
  await page.keyboard.press("n");
  const s1 = await world(
    (s) => s.currentSuggestion === (first + 1) % s0.suggestions.length,
    10000,
    "the next suggestion",
  );
  await page.waitForSelector(`#suggestions li.current[data-index="${s1.currentSuggestion}"]`, { timeout: 5000 });
  await page.waitForTimeout(400);
  await shot(page, "c-next-suggestion");
  await page.keyboard.press("p");
  await world((s) => s.currentSuggestion === first && s.version > s1.version, 10000, "the previous suggestion");
});

test("d: dragging the axis handle adjusts the axis", { timeout: 60000 }, async () => {
  const { page } = gui;
  // The suggestion on the lever, accepted (Enter); at the suggest level the robot fits.
  for (let i = 0; i < ww.state.suggestions.length; i++) {
    const s = ww.state;
    if (dist(s.suggestions[s.currentSuggestion].centroid, lever.centroid) < 0.06) break;
    await page.keyboard.press("n");
    await world((x) => x.version > s.version && x.currentSuggestion !== s.currentSuggestion, 10000, "n");
  }
  await page.keyboard.press("Enter");
  const fitted = await world((s) => !!s.affordance && s.phase >= TaskPhase.AFFORDANCE_SET, 30000, "a fitted joint");
  assert.ok(fitted.hypotheses.length > 0, "hypotheses");
  const h = await page
    .waitForFunction(() => window.__surrogate.handles(), null, { timeout: 10000 })
    .then((j) => j.jsonValue());
  assert.equal(h.mode, "translate");
  const from = h.axis;
  const before = fitted.affordance.axisPointInBase;
  await page.mouse.move(from.x, from.y);
  await page.mouse.down();
  for (let i = 1; i <= 8; i++) await page.mouse.move(from.x + 5 * i, from.y - 4 * i);
  await page.waitForTimeout(200);
  await shot(page, "d-dragging-axis");
  await page.mouse.up();
  const adjusted = (s) => s.events.some((e) => e.version > fitted.version && e.text === "axis adjusted");
  const s = await world(adjusted, 15000, "adjust_axis").catch(async (e) => {
    // Say where the handle was and went (a missed gizmo orbits the view instead).
    const now = await page.evaluate(() => window.__surrogate.handles());
    throw new Error(`${e.message}; handles before ${JSON.stringify(h)}, after ${JSON.stringify(now)}`);
  });
  const moved = dist(s.affordance.axisPointInBase, [before.x, before.y, before.z]);
  const proposed = s.affordanceProposed.axisPointInBase;
  const fromProposed = dist(s.affordance.axisPointInBase, [proposed.x, proposed.y, proposed.z]);
  assert.ok(moved > 0.005, `the axis point moved ${moved.toFixed(4)} m`);
  assert.ok(fromProposed > 0.005, `the axis differs from the proposed one by ${fromProposed.toFixed(4)} m`);
  await page.waitForTimeout(600);
  await shot(page, "d-axis-adjusted");
});

test("f: a second browser watches the same world and cannot command", { timeout: 60000 }, async () => {
  const second = await openGui(browser);
  try {
    const { page } = second;
    const s = await ww.waitFor(() => true, 5000, "a state");
    await pageAt(page, s.version);
    await pageAt(gui.page, s.version);
    const [v1, v2] = await Promise.all([gui.page, page].map((p) => p.evaluate(() => window.__surrogate.version)));
    // Both show the world model's newest version (one may have seen a newer change by now).
    assert.ok(v1 >= Number(s.version) && v2 >= Number(s.version), `versions ${v1}, ${v2} against ${s.version}`);
    assert.equal(await page.evaluate(() => window.__surrogate.controller), gui.clientId);
    assert.equal(await page.evaluate(() => window.__surrogate.inControl), false);
    for (const cmd of ["execute", "cancel", "plan_grasps", "new_task"]) {
      assert.equal(await page.isDisabled(`button[data-cmd="${cmd}"]`), true, `${cmd} is disabled`);
    }
    assert.equal(await page.isDisabled("#autonomy"), true, "the level is disabled");
    const banner = await page.textContent("#banner-watching");
    assert.ok(banner.includes(`watching — ${gui.clientId} has control`), banner);
    // Taking control (or pressing a key) is refused by the service, and the page says so.
    await page.click("#take-control");
    await page.waitForSelector('#messages li.error[data-code="PERMISSION_DENIED"]', { timeout: 10000 });
    await page.keyboard.press("n");
    await page.waitForFunction(
      () => document.querySelectorAll('#messages li.error[data-code="PERMISSION_DENIED"]').length >= 2,
      null,
      { timeout: 10000 },
    );
    assert.equal(ww.state.controller, gui.clientId, "control stays with the first browser");
    await shot(page, "f-second-browser");
  } finally {
    await second.context.close();
  }
});

const moving = (ms) => jw.movedOver(ms) > 1e-3;
const still = (ms) => jw.movedOver(ms) < 1e-4;
/**
 * Waits for the arm to move. A heartbeat late on a loaded machine may have the watchdog stop
 * it first (phase Paused, "robot stopped: ... heartbeat"); the supervisor then resumes it, as
 * he would, once.
 */
async function untilMovingDespiteLateHeartbeats(ms) {
  const end = Date.now() + ms;
  let resumed = false;
  while (!moving(300)) {
    const w = ww.state;
    const stopped = w.events.slice(-3).some((e) => /^robot stopped: .*heartbeat/.test(e.text));
    if (!resumed && w.phase === TaskPhase.PAUSED && stopped) {
      console.log("a late heartbeat stopped the arm before it moved: resuming");
      resumed = true;
      await gui.page.keyboard.press(" ");
    }
    if (Date.now() > end) throw new Error(`timed out waiting for the arm to move (moved ${jw.movedOver(300)})`);
    await new Promise((r) => setTimeout(r, 25));
  }
}

async function until(f, ms, what) {
  const end = Date.now() + ms;
  while (!f()) {
    if (Date.now() > end) throw new Error(`timed out waiting for ${what} (moved ${jw.movedOver(300)})`);
    await new Promise((r) => setTimeout(r, 25));
  }
}

/**
 * A previewed plan on the lever, made through the GUI: a rectangle at the suggest level,
 * n until the suggestion is on the handle, then the approve level: the robot accepts, fits,
 * plans grasps, picks one and previews the motion.
 */
async function planOnLever() {
  const { page } = gui;
  await freshTask(2);
  await page.keyboard.press("0"); // back to the sensor's view
  const rect = await roughRect(page, "lever");
  await ctrlDrag(page, rect);
  let s = await world((s) => s.suggestions.length > 0, 30000, "suggestions");
  for (
    let i = 0;
    i < s.suggestions.length && dist(s.suggestions[s.currentSuggestion].centroid, rect.centroid) >= 0.06;
    i++
  ) {
    const v = s.version;
    await page.keyboard.press("n");
    s = await world((x) => x.version > v && x.currentSuggestion !== undefined, 10000, "n");
  }
  await page.selectOption("#autonomy", "3");
  const done = (s) =>
    s.phase === TaskPhase.PREVIEWED ||
    (s.phase >= TaskPhase.AFFORDANCE_SET && /^fault/.test(s.events.at(-1)?.text ?? ""));
  s = await world(done, 90000, "a plan");
  if (s.phase !== TaskPhase.PREVIEWED) {
    // The robot's pick did not plan: ask again (Plan grasps), as a supervisor would.
    console.log(`the robot's plan failed in ${TaskPhase[s.phase]} (${s.events.at(-1)?.text}): Plan grasps again`);
    await press(page, "plan_grasps");
    s = await world(phase(TaskPhase.PREVIEWED), 90000, "a plan, second try");
  }
  assert.ok(s.plan && s.plan.jointPath.length > 1, "a plan with a joint path");
  return s;
}

test("e: execute, pause, resume and cancel reach the planner's arm", { timeout: 150000 }, async () => {
  const { page } = gui;
  let s = await planOnLever();
  await page.waitForTimeout(800);
  await shot(page, "e-previewed");

  assert.ok(still(500), "the arm is still before Execute");
  await page.evaluate(() => window.__surrogate.heartbeatTiming(true)); // from here on
  await press(page, "execute");
  await world(phase(TaskPhase.EXECUTING), 10000, "execution");
  await until(() => moving(300), 10000, "the arm to move");
  await shot(page, "e-executing");

  let beforeKey = ww.state.version;
  await page.keyboard.press(" ");
  const since = (x) => x.events.filter((e) => e.version > beforeKey && !e.text.startsWith("progress "));
  const pausedSinceKey = (x) =>
    x.phase === TaskPhase.PAUSED && since(x).some((e) => /^(paused|robot stopped)/.test(e.text));
  s = await world(
    (x) => pausedSinceKey(x) || (x.phase === TaskPhase.EXECUTING && since(x).some((e) => e.text === "resumed")),
    10000,
    "paused",
  );
  if (s.phase === TaskPhase.EXECUTING) {
    // A watchdog stop just before the key (a heartbeat late on a loaded machine) made the
    // key a Resume: the arm goes on, and the supervisor presses it again to pause.
    const seen = since(s).map((e) => e.text);
    console.log(`a late heartbeat stopped the arm before the key: ${seen.join(" | ")}`);
    beforeKey = ww.state.version;
    await page.keyboard.press(" ");
    s = await world(pausedSinceKey, 10000, "paused");
  }
  // A watchdog stop first (a heartbeat late on a loaded machine) would make the key a Resume.
  const hbAtPause = await page.evaluate(() => window.__surrogate.heartbeatTiming());
  assert.ok(
    since(s).some((e) => e.text === "paused"),
    `paused by the supervisor; since the key: ${since(s)
      .map((e) => e.text)
      .join(" | ")}; heartbeats ${JSON.stringify(hbAtPause)}`,
  );
  await new Promise((r) => setTimeout(r, 500)); // the controlled stop
  await until(() => still(500), 3000, "the arm to hold still");
  await shot(page, "e-paused");

  await page.keyboard.press(" ");
  await world(phase(TaskPhase.EXECUTING), 10000, "resumed");
  await until(() => moving(300), 10000, "the arm to move again");

  await page.keyboard.press("Escape");
  s = await world(phase(TaskPhase.CANCELLED), 10000, "cancelled");
  await new Promise((r) => setTimeout(r, 500));
  await until(() => still(500), 3000, "the arm to stop after Cancel");
  const fraction = Number(await page.getAttribute("#progress", "data-fraction"));
  assert.ok(fraction > 0, `the progress bar moved (${fraction})`);
  await page.waitForTimeout(500);
  await shot(page, "e-cancelled");
  const hb = await page.evaluate(() => window.__surrogate.heartbeatTiming());
  console.log(`heartbeats: ${hb.ok} ok, longest gap ${hb.maxGapMs.toFixed(0)} ms, longest round trip ${hb.maxRttMs.toFixed(0)} ms`);
  assert.equal(hb.errors, 0, "no heartbeat failed");
});

test("g: a lost heartbeat stops the arm, and the GUI says so", { timeout: 150000 }, async () => {
  const { page, context } = gui;
  await planOnLever();
  await page.keyboard.press("x");
  await world(phase(TaskPhase.EXECUTING), 10000, "execution");
  await untilMovingDespiteLateHeartbeats(10000);
  // The network drops the heartbeats (the page keeps sending them).
  const route = "**/surrogate.v1.SessionService/Heartbeat";
  await context.route(route, (r) => r.abort());
  let s;
  try {
    s = await world(phase(TaskPhase.PAUSED), 10000, "the watchdog's stop");
    await page.waitForSelector("#banner-heartbeat:not([hidden])", { timeout: 5000 });
  } finally {
    await context.unroute(route);
  }
  assert.ok(
    s.events.slice(-4).some((e) => /^robot stopped: .*heartbeat/.test(e.text)),
    "stopped by the watchdog",
  );
  const banner = await page.textContent("#banner-heartbeat");
  assert.match(banner, /heartbeat/);
  await new Promise((r) => setTimeout(r, 500));
  await until(() => still(500), 3000, "the arm to hold still");
  await shot(page, "g-heartbeat-stop");
  // Heartbeats flow again; only the supervisor's Resume moves the arm.
  await new Promise((r) => setTimeout(r, 500));
  assert.ok(still(500), "still without a Resume");
  await page.keyboard.press(" ");
  await world(phase(TaskPhase.EXECUTING), 10000, "resumed");
  assert.equal(await page.isHidden("#banner-heartbeat"), true, "the banner goes with the stop");
  await until(() => moving(300), 10000, "the arm to move again");
  await page.keyboard.press("Escape");
  await world(phase(TaskPhase.CANCELLED), 10000, "cancelled");
});
