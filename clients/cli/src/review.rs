//! `surrogate-cli review`: the after-action review of a session journal, read offline (the
//! service need not run): one line per accepted input, or the world state at one version.

use std::fmt::Write as _;

use surrogate_session::{Review, ReviewStep};

/// The timeline as a table: version, seconds since the first input, who, what, the phase and
/// level after it, and what the world model logged.
pub fn timeline(review: &Review) -> String {
    let t0 = review.steps.first().map_or(0, |s| s.time_ms);
    let by_w = review.steps.iter().map(|s| s.by.len()).max().unwrap_or(0).max(2);
    let input_w = review.steps.iter().map(|s| s.input.len()).max().unwrap_or(0).max(5);
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:>7} {:>9}  {:<by_w$}  {:<input_w$}  {:<16}  {:<10}  events",
        "version", "t s", "by", "input", "phase", "level"
    );
    for s in &review.steps {
        let _ = writeln!(
            out,
            "{:>7} {:>9.3}  {:<by_w$}  {:<input_w$}  {:<16}  {:<10}  {}",
            s.version,
            s.time_ms.saturating_sub(t0) as f64 / 1000.0,
            s.by,
            s.input,
            name(&s.phase),
            name(&s.autonomy),
            s.events.join(" | ")
        );
    }
    let _ = writeln!(out, "{}", summary(review));
    if let Some(t) = &review.torn {
        let _ = writeln!(out, "note: {t}");
    }
    out
}

/// One line: how many inputs, from whom, over how long, and where the task ended.
pub fn summary(review: &Review) -> String {
    let count = |f: &dyn Fn(&ReviewStep) -> bool| review.steps.iter().filter(|s| f(s)).count();
    let span_s = match (review.steps.first(), review.steps.last()) {
        (Some(a), Some(b)) => b.time_ms.saturating_sub(a.time_ms) as f64 / 1000.0,
        _ => 0.0,
    };
    format!(
        "{} inputs over {span_s:.1} s: {} from supervisors, {} from the robot, {} automatic steps, {} restarts; \
         last phase {}",
        review.steps.len(),
        count(&|s| s.by.starts_with("supervisor")),
        count(&|s| s.by == "robot"),
        count(&|s| s.by == "automatic"),
        count(&|s| s.by == "restart"),
        review.steps.last().map_or_else(|| "idle (empty journal)".to_string(), |s| name(&s.phase)),
    )
}

/// The wire name of a serde enum value (`executing`, `approve`).
fn name<T: serde::Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        Ok(other) => other.to_string(),
        Err(_) => "?".into(),
    }
}
