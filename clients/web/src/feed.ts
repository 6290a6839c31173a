// The live cloud: FrameService.StreamFrames in a CLOUD view, stride-downsampled on the
// service, at most a few frames a second; and single frames by id (a selection's frozen frame).
import { create } from "@bufbuild/protobuf";
import { FrameContent, FrameViewSchema, type FrameView, type RgbdFrame } from "./gen/surrogate/v1/frames_pb";
import { StrideSchema } from "./gen/surrogate/v1/perception_service_pb";
import { calls, errorText, frames, sleep } from "./rpc";

export const MAX_RATE_HZ = 5;
/** With software WebGL, where drawing a frame costs more than the frame is worth. */
export const SOFTWARE_RATE_HZ = 2;

export function cloudView(stride: number): FrameView {
  return create(FrameViewSchema, {
    content: FrameContent.CLOUD,
    downsample: { case: "stride", value: create(StrideSchema, { factor: stride }) },
  });
}

export class Feed {
  stride = 2;
  maxRateHz = MAX_RATE_HZ;
  /** Latest frame from the stream (whether shown or not). */
  latest: RgbdFrame | null = null;
  onFrame: (f: RgbdFrame) => void = () => {};
  onStatus: (text: string) => void = () => {};
  received = 0;
  skipped = 0n;
  backend = "";
  private abort: AbortController | null = null;
  private times: number[] = [];

  setStride(s: number): void {
    if (s === this.stride) return;
    this.stride = s;
    this.abort?.abort();
  }

  /** Frames a second over the last few. */
  rate(): number {
    const t = this.times;
    if (t.length < 2) return 0;
    return ((t.length - 1) * 1000) / (t[t.length - 1] - t[0]);
  }

  async run(): Promise<never> {
    for (;;) {
      this.abort = new AbortController();
      const signal = this.abort.signal;
      try {
        const req = { maxRateHz: this.maxRateHz, view: cloudView(this.stride) };
        for await (const r of frames.streamFrames(req, { signal })) {
          if (!r.frame) continue;
          this.received++;
          this.skipped += r.framesSkipped;
          this.backend = r.backend;
          this.times.push(performance.now());
          if (this.times.length > 8) this.times.shift();
          this.latest = r.frame;
          this.onFrame(r.frame);
        }
      } catch (e) {
        if (!signal.aborted) this.onStatus(`frames: ${errorText(e)}`);
      }
      if (!signal.aborted) await sleep(1000);
    }
  }

  /** One frame from the ring, in the same view as the stream. */
  async get(frameId: bigint): Promise<RgbdFrame | undefined> {
    const r = await calls.run(() => frames.getFrame({ frameId, view: cloudView(this.stride) }));
    return r.frame;
  }
}
