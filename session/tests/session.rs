//! The world model's state machine, the control lease, retries, the journal and watchers.
#![expect(clippy::unwrap_used, reason = "tests")]

use proptest::prelude::*;
use surrogate_session::model::MAX_EVENTS;
use surrogate_session::*;

fn rect() -> PixelRect {
    PixelRect { u_min: 100.0, v_min: 80.0, u_max: 180.0, v_max: 160.0 }
}

fn affordance() -> Affordance {
    Affordance {
        joint: JointKind::Revolute,
        axis_point_m: [0.8, 0.1, 0.9],
        axis_direction: [0.0, 0.0, 2.0],
        grasp_point_m: [0.75, 0.05, 0.95],
        force_direction: [-1.0, 0.0, 0.0],
        goal: 0.5,
    }
}

fn suggestions() -> Update {
    Update::Suggestions(vec![
        SuggestionSummary { points: 5000, score: 0.8, centroid_m: [0.8, 0.0, 0.9], normal: [-1.0, 0.0, 0.0] },
        SuggestionSummary { points: 900, score: 0.2, centroid_m: [0.9, 0.2, 0.8], normal: [0.0, 0.0, 1.0] },
    ])
}

fn fitted() -> Update {
    Update::Fitted {
        hypotheses: vec![HypothesisSummary {
            affordance: affordance(),
            score: 0.9,
            description: "lever".into(),
            axis_direction_std_rad: 0.01,
            position_std_m: 0.002,
            radius_m: 0.0,
        }],
        no_model_reason: None,
    }
}

fn grasps() -> Update {
    Update::Grasps(vec![
        GraspSummary {
            quality: 0.9,
            reason: "antipodal".into(),
            position_m: [0.7, 0.0, 0.8],
            approach: [1.0, 0.0, 0.0],
            reachable: true,
            unreachable_reason: String::new(),
        },
        GraspSummary {
            quality: 0.4,
            reason: "narrow".into(),
            position_m: [0.7, 0.1, 0.8],
            approach: [1.0, 0.0, 0.0],
            reachable: true,
            unreachable_reason: String::new(),
        },
    ])
}

fn plan() -> Update {
    Update::Planned(PlanSummary {
        waypoints: 40,
        duration_s: 4.0,
        reachable_fraction: 1.0,
        tool_path_m: vec![],
        joint_path: vec![],
        grasp_waypoint: 0,
    })
}

struct Sup {
    s: Session,
    client: &'static str,
    n: u32,
}

impl Sup {
    fn cmd(&mut self, c: Command) -> Result<Option<std::sync::Arc<Change>>, SessionError> {
        self.n += 1;
        self.s.command(self.client, &format!("{}-{}", self.client, self.n), &c)
    }

    /// One rectangle, its selection and suggestions, then whatever the robot does by itself
    /// at the current level.
    fn select_and_let_the_robot_work(&mut self) {
        self.cmd(Command::Select { op: SelectOp::Add, rect: rect(), view: None }).unwrap();
        self.s.update(&Update::Selection { frame_id: 7, selection_id: 1, points: 9000 }).unwrap();
        self.s.update(&suggestions()).unwrap();
        run_robot(&self.s);
    }
}

fn phase(s: &Session) -> Phase {
    s.snapshot().phase
}

/// The robot's side of the loop: whatever step is due at this level, done with canned results.
fn run_robot(s: &Session) {
    while let Some(step) = s.next_automatic_step() {
        match step {
            AutoStep::AcceptSegment | AutoStep::Execute => {
                s.auto_step(step).unwrap();
            }
            AutoStep::Fit => {
                s.update(&fitted()).unwrap();
            }
            AutoStep::PlanGrasps => {
                s.update(&grasps()).unwrap();
            }
            AutoStep::PickGrasp => {
                s.update(&Update::GraspPicked(0)).unwrap();
            }
            AutoStep::Preview => {
                s.update(&plan()).unwrap();
            }
        }
        if phase(s) == Phase::Executing {
            break;
        }
    }
}

#[test]
fn approve_level_prepares_everything_and_executes_on_approval() {
    let mut sup = Sup { s: Session::in_memory(), client: "alice", n: 0 };
    sup.cmd(Command::TakeControl).unwrap();
    sup.cmd(Command::SetAutonomy(AutonomyLevel::Approve)).unwrap();
    sup.select_and_let_the_robot_work();
    let s = sup.s.clone();
    let st = s.snapshot();
    assert_eq!(st.phase, Phase::Previewed, "approve waits for the supervisor: {:?}", st.events.back());
    assert_eq!(st.segment_points, Some(5000));
    assert_eq!(st.chosen_grasp, Some(0));
    // The stored axis is unit even though the fit's was not.
    assert_eq!(st.affordance.unwrap().axis_direction, [0.0, 0.0, 1.0]);
    sup.cmd(Command::Execute).unwrap();
    s.update(&Update::Progress(Progress { fraction: 0.5, time_s: 2.0 })).unwrap();
    s.update(&Update::Finished { success: true, reason: "goal reached".into() }).unwrap();
    assert_eq!(phase(&s), Phase::Succeeded);
    assert!(sup.n <= 6, "{} supervisor commands", sup.n);
}

#[test]
fn a_new_goal_has_the_robot_pick_its_grasp_again_but_not_the_supervisors() {
    let mut sup = Sup { s: Session::in_memory(), client: "alice", n: 0 };
    let s = sup.s.clone();
    sup.cmd(Command::TakeControl).unwrap();
    sup.cmd(Command::SetAutonomy(AutonomyLevel::Approve)).unwrap();
    sup.select_and_let_the_robot_work();
    assert_eq!(phase(&s), Phase::Previewed);
    assert!(s.snapshot().grasp_picked_by_robot);
    // The robot picked grasp 0 for the fitted goal; the supervisor asks for another.
    let change = sup.cmd(Command::SetGoal(0.4)).unwrap().unwrap();
    let st = s.snapshot();
    assert_eq!((st.phase, st.chosen_grasp, st.plan.is_none()), (Phase::GraspsReady, None, true), "{}", change.event);
    assert!(change.event.contains("picks the grasp again"), "{}", change.event);
    assert_eq!(s.next_automatic_step(), Some(AutoStep::PickGrasp));
    run_robot(&s);
    assert_eq!((phase(&s), s.snapshot().chosen_grasp), (Phase::Previewed, Some(0)));
    // His own pick stays his: a new goal only plans it again.
    sup.cmd(Command::ChooseGrasp(Some(1))).unwrap();
    run_robot(&s);
    assert!(!s.snapshot().grasp_picked_by_robot);
    sup.cmd(Command::SetGoal(0.3)).unwrap();
    let st = s.snapshot();
    assert_eq!((st.phase, st.chosen_grasp), (Phase::GraspChosen, Some(1)));
    assert_eq!(s.next_automatic_step(), Some(AutoStep::Preview));
}

#[test]
fn manual_level_the_supervisor_sets_segment_axis_and_grasp() {
    let mut sup = Sup { s: Session::in_memory(), client: "alice", n: 0 };
    let s = sup.s.clone();
    sup.cmd(Command::TakeControl).unwrap();
    sup.cmd(Command::Select { op: SelectOp::Add, rect: rect(), view: None }).unwrap();
    s.update(&Update::Selection { frame_id: 7, selection_id: 1, points: 9000 }).unwrap();
    assert_eq!(s.next_automatic_step(), None, "manual: the robot does nothing by itself");
    sup.cmd(Command::AcceptSegment).unwrap();
    assert_eq!(s.snapshot().segment_points, Some(9000), "the selection itself is the segment");
    let err = sup.cmd(Command::Fit).unwrap_err();
    assert!(
        matches!(&err, SessionError::FailedPrecondition { phase: Phase::SegmentAccepted, reason } if reason.contains("manual")),
        "{err:?}"
    );
    sup.cmd(Command::SetAffordance(affordance())).unwrap();
    sup.cmd(Command::PlanGrasps).unwrap();
    s.update(&grasps()).unwrap();
    assert!(matches!(sup.cmd(Command::ChooseGrasp(None)), Err(SessionError::FailedPrecondition { .. })));
    sup.cmd(Command::ChooseGrasp(Some(1))).unwrap();
    sup.cmd(Command::Preview).unwrap();
    s.update(&plan()).unwrap();
    sup.cmd(Command::Execute).unwrap();
    assert_eq!(phase(&s), Phase::Executing);
}

#[test]
fn supervised_level_goes_ahead_and_can_be_paused_and_switched_mid_execution() {
    let mut sup = Sup { s: Session::in_memory(), client: "alice", n: 0 };
    let s = sup.s.clone();
    sup.cmd(Command::TakeControl).unwrap();
    sup.cmd(Command::SetAutonomy(AutonomyLevel::Supervised)).unwrap();
    sup.select_and_let_the_robot_work();
    assert_eq!(phase(&s), Phase::Executing, "supervised executes without approval");
    sup.cmd(Command::SetAutonomy(AutonomyLevel::Manual)).unwrap();
    sup.cmd(Command::Pause).unwrap();
    // Adjusting a paused task throws the plan away: resume is refused, preview again.
    sup.cmd(Command::AdjustGrasp { grasp_point_m: [0.7, 0.0, 0.9], force_direction: [0.0, 1.0, 0.0] }).unwrap();
    assert_eq!(phase(&s), Phase::AffordanceSet);
    assert!(matches!(sup.cmd(Command::Resume), Err(SessionError::FailedPrecondition { .. })));
    sup.cmd(Command::Cancel).unwrap();
    assert_eq!(phase(&s), Phase::Cancelled);
}

#[test]
fn out_of_order_commands_say_what_state_the_task_is_in() {
    let mut sup = Sup { s: Session::in_memory(), client: "alice", n: 0 };
    sup.cmd(Command::TakeControl).unwrap();
    let v = sup.s.snapshot().version;
    for c in [Command::Execute, Command::AcceptSegment, Command::NextSuggestion, Command::Resume, Command::Preview] {
        match sup.cmd(c.clone()) {
            Err(SessionError::FailedPrecondition { phase, reason }) => {
                assert_eq!(phase, Phase::Idle);
                assert!(reason.contains("Idle"), "{c:?}: {reason}");
            }
            other => panic!("{c:?}: {other:?}"),
        }
    }
    assert_eq!(sup.s.snapshot().version, v, "refusals change nothing");
    // Bad input names the field.
    let bad = PixelRect { u_max: 50.0, ..rect() };
    assert!(
        matches!(sup.cmd(Command::Select { op: SelectOp::Add, rect: bad, view: None }), Err(SessionError::InvalidArgument { field, .. }) if field == "rect.u_max")
    );
    sup.cmd(Command::Select { op: SelectOp::Add, rect: rect(), view: None }).unwrap();
    sup.s.update(&Update::Selection { frame_id: 1, selection_id: 1, points: 10 }).unwrap();
    sup.cmd(Command::AcceptSegment).unwrap();
    let nan = Affordance { axis_point_m: [f64::NAN, 0.0, 0.0], ..affordance() };
    assert!(
        matches!(sup.cmd(Command::SetAffordance(nan)), Err(SessionError::InvalidArgument { field, .. }) if field == "affordance.axis_point_m")
    );
    let zero = Affordance { force_direction: [0.0; 3], ..affordance() };
    assert!(
        matches!(sup.cmd(Command::SetAffordance(zero)), Err(SessionError::InvalidArgument { field, .. }) if field == "affordance.force_direction")
    );
    // A stale robot result is refused too, and changes nothing.
    let v = sup.s.snapshot().version;
    assert!(matches!(sup.s.update(&plan()), Err(SessionError::FailedPrecondition { .. })));
    assert_eq!(sup.s.snapshot().version, v);
}

#[test]
fn a_retried_command_acts_once() {
    let s = Session::in_memory();
    s.command("alice", "take", &Command::TakeControl).unwrap();
    let first = s.command("alice", "sel-1", &Command::Select { op: SelectOp::Add, rect: rect(), view: None }).unwrap();
    assert!(first.is_some());
    let v = s.snapshot().version;
    for _ in 0..3 {
        assert_eq!(
            s.command("alice", "sel-1", &Command::Select { op: SelectOp::Add, rect: rect(), view: None }).unwrap(),
            None
        );
    }
    assert_eq!(s.snapshot().version, v);
    assert_eq!(s.snapshot().selection_ops.len(), 1);
    // A refused command is refused again under its id, even once it would be accepted.
    assert!(s.command("alice", "exec", &Command::Execute).is_err());
    assert!(s.command("alice", "exec", &Command::Execute).is_err());
}

#[test]
fn a_client_without_control_is_refused() {
    let s = Session::in_memory();
    assert!(matches!(
        s.command("bob", "b1", &Command::Select { op: SelectOp::Add, rect: rect(), view: None }),
        Err(SessionError::PermissionDenied(_))
    ));
    s.command("alice", "a1", &Command::TakeControl).unwrap();
    assert!(
        matches!(s.command("bob", "b2", &Command::TakeControl), Err(SessionError::PermissionDenied(m)) if m.contains("alice"))
    );
    assert!(matches!(s.command("bob", "b3", &Command::Execute), Err(SessionError::PermissionDenied(_))));
    s.command("alice", "a2", &Command::ReleaseControl).unwrap();
    s.command("bob", "b4", &Command::TakeControl).unwrap();
    assert_eq!(s.snapshot().controller.as_deref(), Some("bob"));
}

#[test]
fn a_restart_resumes_from_the_journal_with_the_robot_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("journal.jsonl");
    let before = {
        let (s, torn) = Session::with_journal(&path).unwrap();
        assert!(torn.is_none());
        let mut sup = Sup { s: s.clone(), client: "alice", n: 0 };
        sup.cmd(Command::TakeControl).unwrap();
        sup.cmd(Command::SetAutonomy(AutonomyLevel::Approve)).unwrap();
        sup.select_and_let_the_robot_work();
        sup.cmd(Command::Execute).unwrap();
        s.update(&Update::Progress(Progress { fraction: 0.3, time_s: 1.0 })).unwrap();
        s.snapshot()
    };
    assert_eq!(before.phase, Phase::Executing);
    let (s, _) = Session::with_journal(&path).unwrap();
    let after = s.snapshot();
    assert_eq!(after.phase, Phase::Interrupted, "the robot was moving: it is stopped now");
    assert_eq!(after.version, before.version + 1);
    assert_eq!(after.affordance, before.affordance);
    assert_eq!(after.controller.as_deref(), Some("alice"));
    // Nothing moves until the supervisor confirms, and then only with a fresh plan.
    assert!(matches!(s.command("alice", "r1", &Command::Resume), Err(SessionError::FailedPrecondition { .. })));
    s.command("alice", "c1", &Command::ConfirmResume).unwrap();
    assert_eq!(s.snapshot().phase, Phase::AffordanceSet, "grasps and plan are made again");
    // Retried ids from before the restart still act once.
    assert_eq!(s.command("alice", "alice-1", &Command::TakeControl).unwrap(), None);
    drop(s);

    // A torn last line (a crash mid-write) is dropped and reported; the rest replays.
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new().append(true).open(&path).unwrap();
    f.write_all(b"{\"command\":{\"version\":99,\"ti").unwrap();
    drop(f);
    let (s, torn) = Session::with_journal(&path).unwrap();
    assert!(torn.is_some_and(|t| t.contains("torn")));
    assert_eq!(s.snapshot().phase, Phase::AffordanceSet);
    s.command("alice", "n1", &Command::PlanGrasps).unwrap();
    drop(s);
    let (s, torn) = Session::with_journal(&path).unwrap();
    assert!(torn.is_none(), "the torn line was cut off the file");
    assert_eq!(s.snapshot().events.back().map(|e| e.text.as_str()), Some("grasps requested"));
}

#[test]
fn an_after_action_review_reads_the_journal_back_step_by_step_without_touching_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("journal.jsonl");
    let (mid, end) = {
        let (s, _) = Session::with_journal(&path).unwrap();
        let mut sup = Sup { s: s.clone(), client: "alice", n: 0 };
        sup.cmd(Command::TakeControl).unwrap();
        sup.cmd(Command::SetAutonomy(AutonomyLevel::Approve)).unwrap();
        sup.select_and_let_the_robot_work();
        let mid = s.snapshot();
        sup.cmd(Command::Execute).unwrap();
        s.update(&Update::Progress(Progress { fraction: 0.3, time_s: 1.0 })).unwrap();
        (mid, s.snapshot())
    };
    // A restart while the arm moved, then a crash mid-write.
    drop(Session::with_journal(&path).unwrap());
    {
        use std::io::Write;
        let mut f = std::fs::OpenOptions::new().append(true).open(&path).unwrap();
        f.write_all(b"{\"command\":{\"version\":99,\"ti").unwrap();
    }
    let bytes = std::fs::read(&path).unwrap();

    let r = review(&path).unwrap();
    assert!(r.torn.as_deref().is_some_and(|t| t.contains("torn")), "{:?}", r.torn);
    let versions: Vec<u64> = r.steps.iter().map(|s| s.version).collect();
    assert_eq!(versions, (1..=end.version + 1).collect::<Vec<_>>(), "every version once, in order");
    let first = &r.steps[0];
    assert_eq!((first.by.as_str(), first.input.as_str()), ("supervisor alice", "take_control"));
    assert_eq!(first.controller.as_deref(), Some("alice"));
    assert!(!first.events.is_empty(), "each step says what it logged");
    assert!(r.steps.iter().any(|s| s.by == "robot" && s.input == "suggestions"));
    assert!(r.steps.iter().any(|s| s.by == "automatic" && s.input == "AcceptSegment"));
    let execute = r.steps.iter().find(|s| s.input == "execute").unwrap();
    assert_eq!((execute.phase, execute.autonomy), (Phase::Executing, AutonomyLevel::Approve));
    let last = r.steps.last().unwrap();
    assert_eq!((last.by.as_str(), last.phase), ("restart", Phase::Interrupted));

    // The state at any version is the one watchers saw then.
    assert_eq!(state_at(&path, mid.version).unwrap(), *mid);
    assert_eq!(state_at(&path, end.version).unwrap(), *end);
    assert_eq!(state_at(&path, 0).unwrap(), WorldState::default());
    assert!(matches!(state_at(dir.path().join("none.jsonl"), 0), Err(SessionError::Journal(_))));
    let past = state_at(&path, end.version + 2).unwrap_err();
    assert!(matches!(&past, SessionError::InvalidArgument { field, .. } if field == "version"), "{past:?}");
    assert_eq!(std::fs::read(&path).unwrap(), bytes, "a review leaves the journal as it was, torn line and all");
}

#[test]
fn a_journal_names_its_format_and_one_of_another_format_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("journal.jsonl");
    {
        let (s, _) = Session::with_journal(&path).unwrap();
        let mut sup = Sup { s: s.clone(), client: "alice", n: 0 };
        sup.cmd(Command::TakeControl).unwrap();
        sup.cmd(Command::SetAutonomy(AutonomyLevel::Suggest)).unwrap();
    }
    let text = std::fs::read_to_string(&path).unwrap();
    let (header, rest) = text.split_once('\n').unwrap();
    assert_eq!(header, format!("{{\"journal\":\"surrogate-session\",\"format\":{JOURNAL_FORMAT}}}"));
    // Written before the format line existed: read as format 1.
    let legacy = dir.path().join("legacy.jsonl");
    std::fs::write(&legacy, rest).unwrap();
    let (s, _) = Session::with_journal(&legacy).unwrap();
    assert_eq!(s.snapshot().autonomy, AutonomyLevel::Suggest);
    assert_eq!(review(&legacy).unwrap().steps.len(), 2);
    // A later format is refused before anything is replayed, naming both formats.
    let newer = dir.path().join("newer.jsonl");
    std::fs::write(&newer, format!("{{\"journal\":\"surrogate-session\",\"format\":99}}\n{rest}")).unwrap();
    for e in [Session::with_journal(&newer).map(|_| ()).unwrap_err(), review(&newer).map(|_| ()).unwrap_err()] {
        let m = e.to_string();
        assert!(m.contains("format 99") && m.contains(&format!("format {JOURNAL_FORMAT}")), "{m}");
    }
    assert_eq!(std::fs::read_to_string(&newer).unwrap().lines().count(), 3, "left as it was");
    // Only a torn line (the service died writing its first): it starts afresh, format line first.
    let torn = dir.path().join("torn.jsonl");
    std::fs::write(&torn, "{\"command\":{\"version\":1,\"ti").unwrap();
    let (s, note) = Session::with_journal(&torn).unwrap();
    assert!(note.is_some_and(|n| n.contains("torn")));
    s.command("alice", "t1", &Command::TakeControl).unwrap();
    let text = std::fs::read_to_string(&torn).unwrap();
    assert_eq!(text.lines().next(), Some(header), "{text}");
    assert_eq!(text.lines().count(), 2, "{text}");
}

#[test]
fn a_joint_estimate_says_why_where_it_needs_saying_and_older_journals_still_read() {
    let s = Session::in_memory();
    let plain = EstimateSummary {
        class: "revolute".into(),
        axis_direction: Some([0.0, 0.0, 1.0]),
        confidence: 0.98,
        axis_difference_rad: Some(0.01),
        reason: String::new(),
    };
    s.update(&Update::Estimate(plain.clone())).unwrap();
    assert_eq!(s.snapshot().events.back().map(|e| e.text.as_str()), Some("joint from motion: revolute (0.98)"));
    let why = EstimateSummary { class: "unknown".into(), reason: "the part did not move".into(), ..plain.clone() };
    s.update(&Update::Estimate(why)).unwrap();
    assert_eq!(
        s.snapshot().events.back().map(|e| e.text.as_str()),
        Some("joint from motion: unknown (0.98): the part did not move")
    );
    // An estimate without a reason is written as before, and one written before reasons
    // existed reads as having none.
    let json = serde_json::to_string(&plain).unwrap();
    assert!(!json.contains("reason"), "{json}");
    let old: EstimateSummary =
        serde_json::from_str(r#"{"class":"rigid","axis_direction":null,"confidence":0.5,"axis_difference_rad":null}"#)
            .unwrap();
    assert_eq!(old.reason, "");
}

#[test]
fn stowing_the_arm_waits_for_no_plan_holds_planning_back_and_cancel_stops_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("journal.jsonl");
    let (s, _) = Session::with_journal(&path).unwrap();
    let mut sup = Sup { s: s.clone(), client: "alice", n: 0 };
    assert!(matches!(s.command("bob", "b1", &Command::StowArm), Err(SessionError::PermissionDenied(_))));
    sup.cmd(Command::TakeControl).unwrap();
    sup.cmd(Command::SetAutonomy(AutonomyLevel::Approve)).unwrap();
    sup.select_and_let_the_robot_work();
    assert_eq!(phase(&s), Phase::Previewed);
    // The plan starts where the arm is: no stow under it.
    assert!(matches!(sup.cmd(Command::StowArm), Err(SessionError::FailedPrecondition { .. })));
    sup.cmd(Command::Cancel).unwrap();
    sup.cmd(Command::StowArm).unwrap();
    assert!(s.snapshot().stowing);
    // Nothing plans or moves meanwhile, and the robot takes no step of its own.
    assert!(matches!(sup.cmd(Command::StowArm), Err(SessionError::FailedPrecondition { .. })));
    sup.cmd(Command::Select { op: SelectOp::Add, rect: rect(), view: None }).unwrap();
    s.update(&Update::Selection { frame_id: 8, selection_id: 2, points: 9000 }).unwrap();
    s.update(&suggestions()).unwrap();
    s.auto_step(AutoStep::AcceptSegment).unwrap();
    s.update(&fitted()).unwrap();
    assert_eq!(phase(&s), Phase::AffordanceSet);
    assert_eq!(s.next_automatic_step(), None, "grasps wait for the arm to be stowed");
    assert!(matches!(sup.cmd(Command::PlanGrasps), Err(SessionError::FailedPrecondition { .. })));
    // Cancel stops the stow and leaves the task where it was.
    sup.cmd(Command::Cancel).unwrap();
    assert_eq!(phase(&s), Phase::AffordanceSet);
    assert_eq!(s.snapshot().events.back().map(|e| e.text.as_str()), Some("stow cancelled"));
    s.update(&Update::Stowed { success: false, reason: "cancelled".into() }).unwrap();
    assert!(!s.snapshot().stowing);
    assert!(s.update(&Update::Stowed { success: true, reason: "late".into() }).is_err(), "no stow under way");
    assert_eq!(s.next_automatic_step(), Some(AutoStep::PlanGrasps));
    // A restart mid-stow: the old process's heartbeats stopped the arm, and nothing says it
    // still stows.
    sup.cmd(Command::StowArm).unwrap();
    drop(s);
    drop(sup);
    let (s, _) = Session::with_journal(&path).unwrap();
    assert!(!s.snapshot().stowing);
    assert_eq!(s.snapshot().phase, Phase::AffordanceSet);
}

#[tokio::test]
async fn two_watchers_see_the_same_versions_and_a_slow_one_gets_a_snapshot() {
    let s = Session::in_memory();
    let (mut a, mut b, mut slow) = (s.watch(), s.watch(), s.watch());
    for w in [&mut a, &mut b, &mut slow] {
        assert!(matches!(w.next().await, Some(WatchEvent::Snapshot { missed: 0, .. })));
    }
    s.command("alice", "t", &Command::TakeControl).unwrap();
    for i in 0..10 {
        s.command("alice", &format!("s{i}"), &Command::Select { op: SelectOp::Add, rect: rect(), view: None }).unwrap();
    }
    let (va, vb) = (versions(&mut a, 11).await, versions(&mut b, 11).await);
    assert_eq!(va, (1..=11).collect::<Vec<u64>>());
    assert_eq!(va, vb);
    // The slow watcher has read nothing; after more than the buffer it is sent a snapshot.
    for i in 0..(surrogate_session::hub::WATCH_BUFFER + 10) {
        s.update(&Update::Fault(format!("f{i}"))).unwrap();
    }
    match slow.next().await {
        Some(WatchEvent::Snapshot { state, missed }) => {
            assert_eq!(state.version, s.snapshot().version);
            assert!(missed > surrogate_session::hub::WATCH_BUFFER as u64);
        }
        other => panic!("{other:?}"),
    }
    // The event log is bounded.
    assert!(s.snapshot().events.len() <= MAX_EVENTS);
}

async fn versions(w: &mut Watcher, n: usize) -> Vec<u64> {
    let mut out = Vec::new();
    while out.len() < n {
        match w.next().await {
            Some(WatchEvent::Change(c)) => out.push(c.version),
            other => panic!("{other:?}"),
        }
    }
    out
}

fn any_command() -> impl Strategy<Value = Command> {
    prop_oneof![
        Just(Command::TakeControl),
        Just(Command::ReleaseControl),
        prop_oneof![
            Just(AutonomyLevel::Manual),
            Just(AutonomyLevel::Suggest),
            Just(AutonomyLevel::Approve),
            Just(AutonomyLevel::Supervised)
        ]
        .prop_map(Command::SetAutonomy),
        (0u8..4, -10.0f64..700.0, -10.0f64..500.0, 0.0f64..200.0).prop_map(|(op, u, v, w)| Command::Select {
            op: [SelectOp::Add, SelectOp::Intersect, SelectOp::Remove, SelectOp::Clear][op as usize],
            rect: PixelRect { u_min: u, v_min: v, u_max: u + w, v_max: v + w },
            view: None,
        }),
        Just(Command::NextSuggestion),
        Just(Command::PreviousSuggestion),
        Just(Command::AcceptSegment),
        Just(Command::Fit),
        (0usize..3).prop_map(Command::ChooseHypothesis),
        Just(Command::SetAffordance(affordance())),
        Just(Command::PlanGrasps),
        proptest::option::of(0usize..3).prop_map(Command::ChooseGrasp),
        Just(Command::Preview),
        Just(Command::Execute),
        Just(Command::Pause),
        Just(Command::Resume),
        Just(Command::Cancel),
        Just(Command::ConfirmResume),
        Just(Command::NewTask),
        Just(Command::StowArm),
    ]
}

fn any_update() -> impl Strategy<Value = Update> {
    prop_oneof![
        Just(Update::Selection { frame_id: 1, selection_id: 1, points: 100 }),
        Just(suggestions()),
        Just(fitted()),
        Just(grasps()),
        (0usize..3).prop_map(Update::GraspPicked),
        Just(plan()),
        Just(Update::Progress(Progress { fraction: 0.5, time_s: 1.0 })),
        Just(Update::Finished { success: true, reason: "done".into() }),
        Just(Update::Stowed { success: true, reason: "home".into() }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]
    /// Any sequence of commands, updates and robot steps: no panic, the version grows by
    /// exactly one per accepted input, refusals change nothing, and a journal replays it.
    #[test]
    fn any_sequence_keeps_the_model_consistent(steps in proptest::collection::vec(
        prop_oneof![any_command().prop_map(Ok), any_update().prop_map(Err)], 1..60)
    ) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("j.jsonl");
        let (s, _) = Session::with_journal(&path).unwrap();
        for (i, step) in steps.iter().enumerate() {
            let v = s.snapshot().version;
            let accepted = match step {
                Ok(c) => s.command(if i % 7 == 3 { "bob" } else { "alice" }, &format!("c{i}"), c).is_ok(),
                Err(u) => s.update(u).is_ok(),
            };
            prop_assert_eq!(s.snapshot().version, v + u64::from(accepted), "step {}: {:?}", i, step);
            let st = s.snapshot();
            prop_assert!(!st.grasp_picked_by_robot || st.chosen_grasp.is_some(), "step {}: a robot's pick of no grasp", i);
            if let Some(auto) = s.next_automatic_step()
                && matches!(auto, AutoStep::AcceptSegment | AutoStep::Execute)
            {
                let v2 = s.snapshot().version;
                s.auto_step(auto).unwrap();
                prop_assert_eq!(s.snapshot().version, v2 + 1);
            }
        }
        let want = s.snapshot();
        drop(s);
        let (again, _) = Session::with_journal(&path).unwrap();
        let got = again.snapshot();
        if matches!(want.phase, Phase::Executing | Phase::Paused) {
            prop_assert_eq!(got.phase, Phase::Interrupted);
        } else if want.stowing {
            // The stow stopped with the process; the rest is as it was.
            prop_assert!(!got.stowing);
            prop_assert_eq!(got.phase, want.phase);
            prop_assert_eq!(got.version, want.version + 1);
        } else {
            prop_assert_eq!(&got.events, &want.events);
            prop_assert_eq!(got.as_ref(), want.as_ref());
        }
    }
}

fn allowed(s: &Session) -> Vec<CommandKind> {
    s.snapshot().allowed_commands.clone()
}

#[test]
fn the_state_says_what_the_supervisor_may_do_now() {
    use CommandKind as K;
    let mut sup = Sup { s: Session::in_memory(), client: "alice", n: 0 };
    let s = sup.s.clone();
    // Before anything: control, the level, a selection, a new task, the arm by hand.
    let st = s.snapshot();
    assert_eq!(
        st.allowed_commands,
        [K::TakeControl, K::ReleaseControl, K::SetAutonomy, K::Select, K::NewTask, K::JogJoint, K::StowArm]
    );
    assert!(!st.adjustable && !st.frame_frozen);
    sup.cmd(Command::TakeControl).unwrap();
    sup.cmd(Command::SetAutonomy(AutonomyLevel::Approve)).unwrap();
    assert!(!allowed(&s).contains(&K::JogJoint), "jogging is for the manual level");

    sup.select_and_let_the_robot_work();
    let st = s.snapshot();
    assert_eq!(st.phase, Phase::Previewed);
    assert_eq!(
        st.allowed_commands,
        [
            K::TakeControl,
            K::ReleaseControl,
            K::SetAutonomy,
            K::NextSuggestion,
            K::PreviousSuggestion,
            K::ChooseHypothesis,
            K::SetAffordance,
            K::AdjustAxis,
            K::AdjustGrasp,
            K::SetGoal,
            K::ChooseGrasp,
            K::Preview,
            K::Execute,
            K::Cancel,
            K::NewTask,
        ]
    );
    assert!(st.adjustable && st.frame_frozen);

    sup.cmd(Command::Execute).unwrap();
    let st = s.snapshot();
    assert_eq!(st.allowed_commands, [K::TakeControl, K::SetAutonomy, K::Pause, K::Cancel]);
    assert!(!st.adjustable && !st.frame_frozen, "the views go live while the arm moves");

    sup.cmd(Command::Pause).unwrap();
    let st = s.snapshot();
    assert_eq!(
        st.allowed_commands,
        [
            K::TakeControl,
            K::ReleaseControl,
            K::SetAutonomy,
            K::SetAffordance,
            K::AdjustAxis,
            K::AdjustGrasp,
            K::SetGoal,
            K::Resume,
            K::Cancel,
            K::NewTask,
        ]
    );
    assert!(st.adjustable && !st.frame_frozen);

    sup.cmd(Command::Cancel).unwrap();
    let st = s.snapshot();
    assert_eq!(
        st.allowed_commands,
        [K::TakeControl, K::ReleaseControl, K::SetAutonomy, K::Select, K::NewTask, K::StowArm]
    );
    assert!(!st.adjustable && !st.frame_frozen);
}

#[test]
fn what_is_allowed_is_the_state_machines_rule_where_a_copy_of_it_would_differ() {
    use CommandKind as K;
    let mut sup = Sup { s: Session::in_memory(), client: "alice", n: 0 };
    let s = sup.s.clone();
    sup.cmd(Command::TakeControl).unwrap();
    // Manual: the selection is the segment, but only once it holds points.
    sup.cmd(Command::Select { op: SelectOp::Add, rect: rect(), view: None }).unwrap();
    s.update(&Update::Selection { frame_id: 7, selection_id: 1, points: 0 }).unwrap();
    assert!(!allowed(&s).contains(&K::AcceptSegment));
    assert!(sup.cmd(Command::AcceptSegment).is_err());
    s.update(&Update::Selection { frame_id: 7, selection_id: 1, points: 9000 }).unwrap();
    assert!(allowed(&s).contains(&K::AcceptSegment));
    sup.cmd(Command::AcceptSegment).unwrap();
    sup.cmd(Command::SetAffordance(affordance())).unwrap();
    assert!(s.snapshot().adjustable);
    assert!(allowed(&s).contains(&K::PlanGrasps));
    // While the arm stows nothing is planned, but the stow can be cancelled.
    sup.cmd(Command::StowArm).unwrap();
    let st = allowed(&s);
    assert!(!st.contains(&K::PlanGrasps) && !st.contains(&K::StowArm) && !st.contains(&K::JogJoint), "{st:?}");
    assert!(st.contains(&K::Cancel) && st.contains(&K::AdjustAxis), "{st:?}");
    assert!(matches!(sup.cmd(Command::PlanGrasps), Err(SessionError::FailedPrecondition { .. })));
    sup.cmd(Command::Cancel).unwrap();
    s.update(&Update::Stowed { success: false, reason: "cancelled".into() }).unwrap();
    assert!(allowed(&s).contains(&K::PlanGrasps));
    // At the manual level the supervisor picks the grasp: choose_grasp stays listed for his
    // choice, though the robot's pick is refused.
    sup.cmd(Command::PlanGrasps).unwrap();
    s.update(&grasps()).unwrap();
    assert!(allowed(&s).contains(&K::ChooseGrasp));
    assert!(matches!(sup.cmd(Command::ChooseGrasp(None)), Err(SessionError::FailedPrecondition { .. })));
}

#[test]
fn a_state_read_back_has_what_it_allows_recomputed_and_one_written_before_reads_too() {
    let mut sup = Sup { s: Session::in_memory(), client: "alice", n: 0 };
    sup.cmd(Command::TakeControl).unwrap();
    sup.cmd(Command::Select { op: SelectOp::Add, rect: rect(), view: None }).unwrap();
    let st = sup.s.snapshot();
    assert!(st.frame_frozen);
    let mut json = serde_json::to_value(&*st).unwrap();
    assert_eq!(json["allowed_commands"][0], "take_control");
    let fields = json.as_object_mut().unwrap();
    for derived in ["allowed_commands", "adjustable", "frame_frozen"] {
        fields.remove(derived);
    }
    let before: WorldState = serde_json::from_value(json.clone()).unwrap();
    assert_eq!(before, *st, "a state written before the derived fields existed");
    let fields = json.as_object_mut().unwrap();
    fields.insert("allowed_commands".into(), serde_json::json!(["execute"]));
    fields.insert("adjustable".into(), true.into());
    fields.insert("frame_frozen".into(), false.into());
    let claimed: WorldState = serde_json::from_value(json).unwrap();
    assert_eq!(claimed, *st, "what a state claims is allowed is not taken from it");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]
    /// Any sequence: a command whose kind the state did not list is refused, and one it listed
    /// from the client in control is refused only for its arguments; the derived fields agree
    /// with the rest and survive a round trip through JSON.
    #[test]
    fn what_the_state_allows_is_what_the_state_machine_accepts(steps in proptest::collection::vec(
        prop_oneof![any_command().prop_map(Ok), any_update().prop_map(Err)], 1..60)
    ) {
        let s = Session::in_memory();
        for (i, step) in steps.iter().enumerate() {
            let before = s.snapshot();
            match step {
                Ok(c) => {
                    let client = if i % 7 == 3 { "bob" } else { "alice" };
                    let result = s.command(client, &format!("c{i}"), c);
                    if !before.allowed_commands.contains(&c.kind()) {
                        prop_assert!(result.is_err(), "step {}: {:?} was not listed in {:?}", i, c, before.phase);
                    } else if before.controller.as_deref() == Some(client) {
                        let robot_pick_at_manual =
                            matches!(c, Command::ChooseGrasp(None)) && before.autonomy == AutonomyLevel::Manual;
                        match result {
                            Ok(_) | Err(SessionError::InvalidArgument { .. }) => {}
                            Err(SessionError::FailedPrecondition { .. }) if robot_pick_at_manual => {}
                            Err(e) => prop_assert!(false, "step {}: {:?} was listed, refused: {}", i, c, e),
                        }
                    }
                }
                Err(u) => {
                    let _ = s.update(u);
                }
            }
            if let Some(auto) = s.next_automatic_step()
                && matches!(auto, AutoStep::AcceptSegment | AutoStep::Execute)
            {
                s.auto_step(auto).unwrap();
            }
            let st = s.snapshot();
            let adjust = [CommandKind::AdjustAxis, CommandKind::AdjustGrasp, CommandKind::SetGoal];
            prop_assert_eq!(st.adjustable, adjust.iter().all(|k| st.allowed_commands.contains(k)));
            prop_assert_eq!(st.frame_frozen, st.phase.frame_frozen());
            let back: WorldState = serde_json::from_str(&serde_json::to_string(&*st).unwrap()).unwrap();
            prop_assert_eq!(&back, &*st);
        }
    }
}
