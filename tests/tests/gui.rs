//! The browser GUI in headless Chromium (Playwright, WebGL through SwiftShader) against the
//! real stack: the service on the simulated busy box (CPU backend) serving the GUI and
//! gRPC-web, and the planner. The browser tests themselves are `clients/web/tests` (Node's
//! test runner); this starts the stack on 127.0.0.1:0 and runs them against it.

#![allow(clippy::unwrap_used, reason = "tests: a failed expectation should panic")]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

mod common;
use common::{SERIAL, stack};

fn web_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../clients/web")
}

/// What the browser tests need that is not built here: why they cannot run, if so.
fn missing_prerequisite(web: &Path) -> Option<String> {
    if !web.join("dist/index.html").is_file() {
        return Some("the GUI is not built (bash clients/web/build.sh)".into());
    }
    if !web.join("node_modules/playwright-core").is_dir() {
        return Some("clients/web/node_modules has no playwright-core (bash clients/web/build.sh)".into());
    }
    if !Path::new("/usr/bin/chromium").is_file() {
        return Some("no /usr/bin/chromium (apt-get install chromium, or bash scripts/setup)".into());
    }
    if Command::new("node").arg("--version").output().is_err() {
        return Some("no node on PATH".into());
    }
    None
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_supervisor_gui_works_in_a_real_browser() {
    let web = web_dir();
    if let Some(why) = missing_prerequisite(&web) {
        assert!(std::env::var("SURROGATE_REQUIRE_GUI").as_deref() != Ok("1"), "SURROGATE_REQUIRE_GUI=1 but {why}");
        eprintln!("skipping the browser GUI tests: {why}");
        return;
    }
    let _serial = SERIAL.lock().await;
    let stack = stack(None).await;
    let url = format!("http://{}", stack.service().addr);
    let tests = web.join("tests");
    let run = tokio::task::spawn_blocking(move || {
        Command::new("node").arg("--test").arg("--test-concurrency=1").arg(&tests).env("SURROGATE_URL", url).output()
    });
    let out = tokio::time::timeout(Duration::from_secs(600), run).await.unwrap().unwrap().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    println!("{stdout}");
    eprintln!("{stderr}");
    assert!(out.status.success(), "the browser tests failed ({}):\n{stdout}\n{stderr}", out.status);
}
