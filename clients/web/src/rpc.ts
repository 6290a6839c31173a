// The service over gRPC-web on the page's own origin, the supervisor's identity, and
// commands with stable ids (a retry after a network error reuses the id, so it acts once).
import { create } from "@bufbuild/protobuf";
import { Code, ConnectError, createClient } from "@connectrpc/connect";
import { createGrpcWebTransport } from "@connectrpc/connect-web";
import { FrameService } from "./gen/surrogate/v1/frames_pb";
import {
  CommandRequestSchema,
  SessionService,
  type CommandRequest,
  type CommandResponse,
} from "./gen/surrogate/v1/session_pb";
import { SimulatorService } from "./gen/surrogate/v1/simulator_pb";

export const transport = createGrpcWebTransport({ baseUrl: location.origin });
export const session = createClient(SessionService, transport);
export const frames = createClient(FrameService, transport);
export const simulator = createClient(SimulatorService, transport);
/** For the last call of a closing tab: the browser finishes a keepalive fetch after unload. */
export const closingSession = createClient(
  SessionService,
  createGrpcWebTransport({
    baseUrl: location.origin,
    fetch: (input, init) => globalThis.fetch(input, { ...init, keepalive: true }),
  }),
);

/** A random id per tab, kept across reloads of the tab (sessionStorage). */
export function clientId(): string {
  const key = "surrogate.clientId";
  let id = sessionStorage.getItem(key);
  if (!id) {
    const hex = crypto.randomUUID().replace(/-/g, "").slice(0, 8);
    id = `gui-${hex}`;
    sessionStorage.setItem(key, id);
  }
  return id;
}

/**
 * At most `n` calls at a time. Plain http is HTTP/1.1: a browser opens 6 connections per
 * origin and each open stream holds one (Watch, StreamFrames, WatchRobot), so ordinary
 * calls share two and the heartbeat keeps the sixth to itself.
 */
export class Limiter {
  private running = 0;
  private queue: Array<() => void> = [];
  constructor(private readonly n: number) {}

  async run<T>(f: () => Promise<T>): Promise<T> {
    if (this.running >= this.n) {
      await new Promise<void>((resolve) => this.queue.push(resolve));
    }
    this.running++;
    try {
      return await f();
    } finally {
      this.running--;
      this.queue.shift()?.();
    }
  }
}

export const calls = new Limiter(2);

const CODE_NAMES: Record<number, string> = {
  [Code.Canceled]: "CANCELLED",
  [Code.Unknown]: "UNKNOWN",
  [Code.InvalidArgument]: "INVALID_ARGUMENT",
  [Code.DeadlineExceeded]: "DEADLINE_EXCEEDED",
  [Code.NotFound]: "NOT_FOUND",
  [Code.AlreadyExists]: "ALREADY_EXISTS",
  [Code.PermissionDenied]: "PERMISSION_DENIED",
  [Code.ResourceExhausted]: "RESOURCE_EXHAUSTED",
  [Code.FailedPrecondition]: "FAILED_PRECONDITION",
  [Code.Aborted]: "ABORTED",
  [Code.OutOfRange]: "OUT_OF_RANGE",
  [Code.Unimplemented]: "UNIMPLEMENTED",
  [Code.Internal]: "INTERNAL",
  [Code.Unavailable]: "UNAVAILABLE",
  [Code.DataLoss]: "DATA_LOSS",
  [Code.Unauthenticated]: "UNAUTHENTICATED",
};

export function codeName(e: unknown): string {
  return e instanceof ConnectError ? (CODE_NAMES[e.code] ?? `code ${e.code}`) : "ERROR";
}

export function errorText(e: unknown): string {
  if (e instanceof ConnectError) return e.rawMessage || e.message;
  return e instanceof Error ? e.message : String(e);
}

/** Errors where the request may not have reached the service: worth a retry. */
function isNetworkError(e: unknown): boolean {
  if (!(e instanceof ConnectError)) return true;
  return e.code === Code.Unavailable || (e.code === Code.Unknown && /fetch|network/i.test(e.message));
}

export const sleep = (ms: number) => new Promise<void>((r) => setTimeout(r, ms));

export type Action = CommandRequest["action"];

/** What the GUI is told about every command (for the message area and the event log). */
export interface CommandOutcome {
  name: string;
  ok: boolean;
  response?: CommandResponse;
  code?: string;
  message?: string;
}

export class Commander {
  /** Called after every command, failed or not. */
  onOutcome: (o: CommandOutcome) => void = () => {};
  /** Commands in flight (the GUI shows a busy marker). */
  inFlight = 0;
  onBusy: (n: number) => void = () => {};

  constructor(readonly clientId: string) {}

  async send(action: Action): Promise<CommandOutcome> {
    const name = action.case ?? "nothing";
    const req = create(CommandRequestSchema, {
      clientId: this.clientId,
      commandId: crypto.randomUUID(),
      action,
    });
    this.inFlight++;
    this.onBusy(this.inFlight);
    let outcome: CommandOutcome;
    try {
      outcome = { name, ok: true, response: await this.withRetry(req) };
    } catch (e) {
      outcome = { name, ok: false, code: codeName(e), message: errorText(e) };
    } finally {
      this.inFlight--;
      this.onBusy(this.inFlight);
    }
    this.onOutcome(outcome);
    return outcome;
  }

  private async withRetry(req: CommandRequest): Promise<CommandResponse> {
    const delays = [250, 500, 1000, 2000, 4000];
    for (let attempt = 0; ; attempt++) {
      try {
        return await calls.run(() => session.command(req));
      } catch (e) {
        if (!isNetworkError(e) || attempt >= delays.length) throw e;
        await sleep(delays[attempt]);
      }
    }
  }
}
