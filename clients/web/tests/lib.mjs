// Shared by the GUI tests: the browser (headless Chromium through playwright-core, launched
// as docs/grpc-web.md, Browser tests, says), the service's URL, and the Node-side clients.
import { mkdirSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

export * from "../dist-node/helper.mjs";

export const here = dirname(fileURLToPath(import.meta.url));
export const RESULTS = join(here, "..", "test-results");
mkdirSync(RESULTS, { recursive: true });

export const URL = (process.env.SURROGATE_URL ?? "http://127.0.0.1:50051").replace(/\/+$/, "");

export async function launch() {
  return chromium.launch({
    executablePath: process.env.CHROMIUM ?? "/usr/bin/chromium",
    headless: true,
    args: [
      "--no-sandbox",
      "--disable-background-networking",
      "--disable-component-update",
      "--disable-sync",
      "--no-first-run",
      "--use-angle=swiftshader",
      "--enable-unsafe-swiftshader",
    ],
  });
}

/** A page on the GUI, with its console errors collected, once the world model is in. */
export async function openGui(browser, { width = 1400, height = 860 } = {}) {
  const context = await browser.newContext({ viewport: { width, height } });
  const page = await context.newPage();
  const errors = [];
  page.on("console", (m) => {
    if (m.type() === "error") errors.push(m.text());
  });
  page.on("pageerror", (e) => errors.push(String(e)));
  await page.goto(URL);
  await page.waitForFunction(() => window.__surrogate?.connected && window.__surrogate.hasState, null, {
    timeout: 20000,
  });
  return { context, page, errors };
}

export async function shot(page, name) {
  await page.screenshot({ path: join(RESULTS, `${name}.png`) });
}

export const hook = (page, expr) => page.evaluate(expr);
