// Keyboard bindings (shown in the on-screen help). Keys typed into a form field are the field's.

export interface KeyActions {
  next: () => void;
  previous: () => void;
  accept: () => void;
  fit: () => void;
  hypothesis: () => void;
  grasp: (step: number) => void;
  robotPicks: () => void;
  planGrasps: () => void;
  preview: () => void;
  execute: () => void;
  pauseResume: () => void;
  cancel: () => void;
  handleMode: () => void;
  resetView: () => void;
  help: () => void;
}

function typing(t: EventTarget | null): boolean {
  if (!(t instanceof HTMLElement)) return false;
  return (
    t.isContentEditable ||
    t instanceof HTMLInputElement ||
    t instanceof HTMLTextAreaElement ||
    t instanceof HTMLSelectElement
  );
}

export function bindKeys(a: KeyActions): void {
  window.addEventListener("keydown", (e) => {
    if (e.repeat && e.key !== "n" && e.key !== "p") return;
    if (typing(e.target)) {
      if (e.key === "Escape") (e.target as HTMLElement).blur();
      return;
    }
    const ctrl = e.ctrlKey || e.metaKey;
    let handled = true;
    if (e.key === "Enter") {
      if (ctrl) a.execute();
      else a.accept();
    } else if (ctrl || e.altKey) {
      handled = false; // leave the browser's and the drawing's modifiers alone
    } else {
      switch (e.key) {
        case "n":
          a.next();
          break;
        case "p":
          a.previous();
          break;
        case "f":
          a.fit();
          break;
        case "h":
          a.hypothesis();
          break;
        case "g":
          a.grasp(1);
          break;
        case "G":
          a.grasp(-1);
          break;
        case "r":
          a.robotPicks();
          break;
        case "b":
          a.planGrasps();
          break;
        case "v":
          a.preview();
          break;
        case "x":
          a.execute();
          break;
        case " ":
          a.pauseResume();
          break;
        case "Escape":
          a.cancel();
          break;
        case "t":
          a.handleMode();
          break;
        case "0":
          a.resetView();
          break;
        case "?":
          a.help();
          break;
        default:
          handled = false;
      }
    }
    if (handled) e.preventDefault();
  });
}
