// Drawing the rough rectangle on the 3D view: Ctrl (or Cmd) + drag. A plain drag keeps
// orbiting. Ctrl alone starts a new selection, Ctrl+Shift adds, Ctrl+Alt intersects,
// Ctrl+Alt+Shift removes.
import { SelectOp } from "./gen/surrogate/v1/affordance_pb";

export interface DrawnRect {
  op: SelectOp;
  /** A new selection: replaces whatever is selected. */
  replace: boolean;
  /** Client pixels. */
  x0: number;
  y0: number;
  x1: number;
  y1: number;
}

export function opOf(e: { shiftKey: boolean; altKey: boolean }): { op: SelectOp; replace: boolean; label: string } {
  if (e.altKey && e.shiftKey) return { op: SelectOp.REMOVE, replace: false, label: "remove" };
  if (e.altKey) return { op: SelectOp.INTERSECT, replace: false, label: "intersect" };
  if (e.shiftKey) return { op: SelectOp.ADD, replace: false, label: "add" };
  return { op: SelectOp.ADD, replace: true, label: "new" };
}

export class RectDrawing {
  private start: { x: number; y: number; id: number } | null = null;
  private box: HTMLDivElement;
  onStart: () => void = () => {};
  onEnd: () => void = () => {};
  onRect: (r: DrawnRect) => void = () => {};

  constructor(private readonly container: HTMLElement) {
    this.box = document.createElement("div");
    this.box.className = "select-rect";
    this.box.hidden = true;
    container.appendChild(this.box);
    // Capture phase on the container: runs before the controls on the canvas see the event.
    container.addEventListener("pointerdown", (e) => this.down(e), { capture: true });
    window.addEventListener("pointermove", (e) => this.move(e), { capture: true });
    window.addEventListener("pointerup", (e) => this.up(e), { capture: true });
  }

  get active(): boolean {
    return this.start !== null;
  }

  cancel(): void {
    if (!this.start) return;
    this.start = null;
    this.box.hidden = true;
    this.onEnd();
  }

  private down(e: PointerEvent): void {
    if (e.button !== 0 || !(e.ctrlKey || e.metaKey)) return;
    if (!(e.target instanceof HTMLCanvasElement)) return;
    e.preventDefault();
    e.stopPropagation();
    this.start = { x: e.clientX, y: e.clientY, id: e.pointerId };
    this.onStart();
    this.draw(e);
  }

  private move(e: PointerEvent): void {
    if (!this.start || e.pointerId !== this.start.id) return;
    e.stopPropagation();
    this.draw(e);
  }

  private up(e: PointerEvent): void {
    if (!this.start || e.pointerId !== this.start.id) return;
    e.stopPropagation();
    const s = this.start;
    this.start = null;
    this.box.hidden = true;
    this.onEnd();
    const { op, replace } = opOf(e);
    const r = {
      op,
      replace,
      x0: Math.min(s.x, e.clientX),
      y0: Math.min(s.y, e.clientY),
      x1: Math.max(s.x, e.clientX),
      y1: Math.max(s.y, e.clientY),
    };
    if (r.x1 - r.x0 >= 3 && r.y1 - r.y0 >= 3) this.onRect(r);
  }

  private draw(e: PointerEvent): void {
    if (!this.start) return;
    const c = this.container.getBoundingClientRect();
    const x0 = Math.min(this.start.x, e.clientX) - c.left;
    const y0 = Math.min(this.start.y, e.clientY) - c.top;
    const { label } = opOf(e);
    this.box.hidden = false;
    this.box.dataset.op = label;
    this.box.style.left = `${x0}px`;
    this.box.style.top = `${y0}px`;
    this.box.style.width = `${Math.abs(e.clientX - this.start.x)}px`;
    this.box.style.height = `${Math.abs(e.clientY - this.start.y)}px`;
  }
}
