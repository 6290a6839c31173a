//! `surrogate-cli review` on a journal written by a real session: the binary itself, run
//! as an operator would after a task.
#![expect(clippy::unwrap_used, reason = "tests")]

use std::process::Command as Process;

use surrogate_session::{AutonomyLevel, Command, PixelRect, SelectOp, Session, Update, WorldState};

fn cli(args: &[&str]) -> std::process::Output {
    Process::new(env!("CARGO_BIN_EXE_surrogate-cli")).args(args).output().unwrap()
}

#[test]
fn review_prints_each_input_and_the_state_at_a_version() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("session.jsonl");
    let at_selection = {
        let (s, _) = Session::with_journal(&path).unwrap();
        s.command("alice", "a1", &Command::TakeControl).unwrap();
        s.command("alice", "a2", &Command::SetAutonomy(AutonomyLevel::Suggest)).unwrap();
        let rect = PixelRect { u_min: 100.0, v_min: 80.0, u_max: 180.0, v_max: 160.0 };
        s.command("alice", "a3", &Command::Select { op: SelectOp::Add, rect, view: None }).unwrap();
        s.update(&Update::Selection { frame_id: 7, selection_id: 1, points: 9000 }).unwrap();
        s.snapshot()
    };
    let p = path.to_str().unwrap();

    let out = cli(&["review", p]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<&str> = text.lines().collect();
    assert!(rows[0].starts_with("version"), "{text}");
    assert!(rows[1].contains("supervisor alice") && rows[1].contains("take_control"), "{text}");
    assert!(rows[3].contains("select") && rows[3].contains("selecting"), "{text}");
    assert!(rows[4].contains("robot") && rows[4].contains("9000 points selected"), "{text}");
    assert!(text.contains("4 inputs over") && text.contains("3 from supervisors, 1 from the robot"), "{text}");

    let out = cli(&["review", p, "--json"]);
    let steps: Vec<serde_json::Value> =
        String::from_utf8(out.stdout).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(steps.len(), 4);
    assert_eq!(steps[1]["autonomy"], "suggest");

    let out = cli(&["review", p, "--at", "4"]);
    assert!(out.status.success());
    let state: WorldState = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(state, *at_selection);

    let out = cli(&["review", p, "--at", "5"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("version") && err.contains("last version 4"), "{err}");
    let out = cli(&["review", dir.path().join("none.jsonl").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("none.jsonl"));
}
