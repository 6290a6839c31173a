// The shared world model as this tab sees it: SessionService.Watch (a snapshot, then every
// change), reconnecting with backoff when the stream ends; a fresh snapshot replaces the state.
import { CommandKind, TaskPhase, type WorldState } from "./gen/surrogate/v1/session_pb";
import { errorText, session, sleep } from "./rpc";

/** A comparable key of some parts of the world state, so a view redraws only when they change
 * (the generated messages hold bigints, which JSON cannot write as they are). */
export function changeKey(parts: unknown[]): string {
  return JSON.stringify(parts, (_, v) => (typeof v === "bigint" ? v.toString() : v));
}

export type Listener = (state: WorldState, previous: WorldState | null) => void;

export interface Connection {
  connected: boolean;
  /** Why the last stream ended, when not connected. */
  reason: string;
  /** When the next attempt starts (ms since epoch), when not connected. */
  retryAt: number;
  /** Changes skipped by the last catch-up snapshot. */
  missed: bigint;
}

export class WorldStore {
  state: WorldState | null = null;
  connection: Connection = { connected: false, reason: "connecting", retryAt: 0, missed: 0n };
  private listeners = new Set<Listener>();
  private connListeners = new Set<(c: Connection) => void>();
  private abort: AbortController | null = null;

  onChange(f: Listener): void {
    this.listeners.add(f);
  }

  onConnection(f: (c: Connection) => void): void {
    this.connListeners.add(f);
  }

  private setConnection(c: Partial<Connection>): void {
    this.connection = { ...this.connection, ...c };
    for (const f of this.connListeners) f(this.connection);
  }

  private apply(next: WorldState): void {
    const previous = this.state;
    this.state = next;
    for (const f of this.listeners) {
      try {
        f(next, previous);
      } catch (e) {
        console.error("world listener", e);
      }
    }
  }

  async run(): Promise<never> {
    let backoff = 250;
    for (;;) {
      this.abort = new AbortController();
      let reason = "the stream ended";
      try {
        for await (const ev of session.watch({}, { signal: this.abort.signal })) {
          if (!this.connection.connected) this.setConnection({ connected: true, reason: "" });
          backoff = 250;
          if (ev.kind.case === "snapshot") {
            if (ev.missed > 0n) this.setConnection({ missed: ev.missed });
            this.apply(ev.kind.value);
          } else if (ev.kind.case === "change" && ev.kind.value.state) {
            this.apply(ev.kind.value.state);
          }
        }
      } catch (e) {
        reason = errorText(e);
      }
      this.setConnection({ connected: false, reason, retryAt: Date.now() + backoff });
      await sleep(backoff);
      backoff = Math.min(backoff * 2, 4000);
    }
  }
}

export function phaseName(p: TaskPhase | undefined): string {
  if (p === undefined) return "–";
  return (TaskPhase[p] ?? String(p)).replace(/_/g, " ");
}

export function isTerminal(p: TaskPhase): boolean {
  return p === TaskPhase.SUCCEEDED || p === TaskPhase.FAILED || p === TaskPhase.CANCELLED;
}

/** Whether the world model accepts the command with this wire name (`accept_segment`, ...) now
 * from the client in control: the state lists what its own rules allow, so none are copied here. */
export function allows(s: WorldState, cmd: string): boolean {
  const kind = CommandKind[cmd.toUpperCase() as keyof typeof CommandKind] as CommandKind | undefined;
  return kind !== undefined && s.allowedCommands.includes(kind);
}
