// The controlling tab's heartbeat, in a worker so that a busy page (decoding a cloud,
// software WebGL) cannot delay it: SessionService.Heartbeat every `periodMs` while the tab
// holds control, one call at a time (plain http gives it one connection of the six). A reply
// later than the period sends the next beat at once: the gap the planner's watchdog sees is
// then the round trip, not the round trip rounded up to the next tick of a fixed timer.
import { createClient } from "@connectrpc/connect";
import { createGrpcWebTransport } from "@connectrpc/connect-web";
import { SessionService } from "./gen/surrogate/v1/session_pb";

export interface HeartbeatConfig {
  clientId: string;
  active: boolean;
  periodMs: number;
}

export interface HeartbeatReport {
  sent: number;
  ok: number;
  errors: number;
  lastError: string;
  /** Since the last report: longest gap between two sends, longest round trip (ms). */
  maxGapMs: number;
  maxRttMs: number;
}

const session = createClient(SessionService, createGrpcWebTransport({ baseUrl: self.location.origin }));
let config: HeartbeatConfig = { clientId: "", active: false, periodMs: 100 };
let timer: ReturnType<typeof setTimeout> | undefined;
let inFlight = false;
const report: HeartbeatReport = { sent: 0, ok: 0, errors: 0, lastError: "", maxGapMs: 0, maxRttMs: 0 };
let lastSent = 0;

/** The next beat one period after the last was sent (at once if that has passed). */
function schedule(): void {
  if (timer) clearTimeout(timer);
  timer = undefined;
  if (!config.active) return;
  const wait = lastSent > 0 ? Math.max(0, lastSent + config.periodMs - performance.now()) : 0;
  timer = setTimeout(beat, wait);
}

function beat(): void {
  timer = undefined;
  if (!config.active || inFlight) return;
  inFlight = true;
  const t0 = performance.now();
  if (lastSent > 0) report.maxGapMs = Math.max(report.maxGapMs, t0 - lastSent);
  lastSent = t0;
  report.sent++;
  session
    .heartbeat({ clientId: config.clientId })
    .then(() => report.ok++)
    .catch((e: unknown) => {
      report.errors++;
      report.lastError = e instanceof Error ? e.message : String(e);
    })
    .finally(() => {
      inFlight = false;
      report.maxRttMs = Math.max(report.maxRttMs, performance.now() - t0);
      postMessage({ ...report });
      report.maxGapMs = 0;
      report.maxRttMs = 0;
      schedule();
    });
}

self.onmessage = (e: MessageEvent<HeartbeatConfig>) => {
  config = e.data;
  if (!config.active) lastSent = 0;
  // Stops the timer when inactive; a beat in flight schedules the next itself.
  if (!inFlight) schedule();
};
