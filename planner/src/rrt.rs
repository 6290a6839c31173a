//! RRT-Connect in joint space (Kuffner & LaValle 2000) with shortcut smoothing.
//!
//! Both trees grow by steps of at most `step` (largest joint change); every edge is checked
//! with [`CollisionChecker::motion_valid`]. Sampling is uniform within the joint limits
//! (continuous joints: [-pi, pi] widened to contain start and goal). Seeded: the same query
//! with the same seed gives the same path.

use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::collision::CollisionChecker;
use crate::error::{PlannerError, Result};

/// Planner settings.
#[derive(Debug, Clone)]
pub struct RrtOptions {
    /// Largest joint change of one tree edge, rad or m.
    pub step: f64,
    /// Tree extensions before giving up.
    pub max_iterations: usize,
    /// Wall-clock budget for the search.
    pub budget: Duration,
    /// Shortcut attempts after a path is found.
    pub shortcut_attempts: usize,
    /// Each corner left after shortcutting is rounded with an arc that leaves it at most
    /// this far along either segment (rad or m, joint space; 0 keeps sharp corners). The
    /// time parameterisation takes a sharp corner almost at rest; an arc of radius `r` at
    /// about `sqrt(acceleration * r)`.
    pub blend_radius: f64,
    pub rng_seed: u64,
}

impl Default for RrtOptions {
    fn default() -> Self {
        RrtOptions {
            step: 0.3,
            max_iterations: 20_000,
            budget: Duration::from_secs(5),
            shortcut_attempts: 60,
            blend_radius: 0.8,
            rng_seed: 0,
        }
    }
}

/// Largest joint offset (rad or m) tried when freeing a start in contact, and the tries.
const START_FIX_MAX_OFFSET: f64 = 0.3;
const START_FIX_TRIES: usize = 300;

/// A collision-free configuration near `start`, searched in growing neighbourhoods.
fn free_start_near(checker: &CollisionChecker, start: &[f64], seed: u64) -> Option<Vec<f64>> {
    let chain = checker.chain();
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x5eed);
    for i in 0..START_FIX_TRIES {
        let radius = START_FIX_MAX_OFFSET * (i + 1) as f64 / START_FIX_TRIES as f64;
        let q: Vec<f64> = start
            .iter()
            .zip(&chain.joints)
            .map(|(&v, j)| (v + rng.random_range(-radius..=radius)).clamp(j.lower, j.upper))
            .collect();
        if checker.contact(&q).is_none() {
            return Some(q);
        }
    }
    None
}

/// How a plan was found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlanStats {
    pub iterations: usize,
    pub tree_nodes: usize,
    /// Configuration validity checks (search and smoothing).
    pub validity_checks: u64,
    pub planning_time_s: f64,
    /// Waypoints before and after smoothing.
    pub raw_waypoints: usize,
    pub waypoints: usize,
    /// True if the straight segment from start to goal was free.
    pub direct: bool,
}

#[derive(Debug)]
struct Tree {
    nodes: Vec<Vec<f64>>,
    parent: Vec<usize>,
}

impl Tree {
    fn new(root: Vec<f64>) -> Self {
        Tree { nodes: vec![root], parent: vec![0] }
    }

    fn nearest(&self, q: &[f64]) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (i, n) in self.nodes.iter().enumerate() {
            let d: f64 = n.iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum();
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }

    fn path_to_root(&self, mut i: usize) -> Vec<Vec<f64>> {
        let mut out = vec![self.nodes[i].clone()];
        while i != 0 {
            i = self.parent[i];
            out.push(self.nodes[i].clone());
        }
        out
    }
}

enum Extend {
    Reached(usize),
    Advanced(usize),
    Trapped,
}

fn steer(from: &[f64], to: &[f64], step: f64) -> (Vec<f64>, bool) {
    let d = from.iter().zip(to).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    if d <= step {
        return (to.to_vec(), true);
    }
    let t = step / d;
    (from.iter().zip(to).map(|(a, b)| a + (b - a) * t).collect(), false)
}

fn extend(tree: &mut Tree, q: &[f64], checker: &CollisionChecker, step: f64) -> Extend {
    let near = tree.nearest(q);
    let (q_new, reached) = steer(&tree.nodes[near], q, step);
    if !checker.motion_valid(&tree.nodes[near], &q_new) {
        return Extend::Trapped;
    }
    tree.nodes.push(q_new);
    tree.parent.push(near);
    let id = tree.nodes.len() - 1;
    if reached { Extend::Reached(id) } else { Extend::Advanced(id) }
}

/// Plans a collision-free joint path from `start` to `goal` (both must be valid), smoothed.
pub fn plan(
    checker: &CollisionChecker,
    start: &[f64],
    goal: &[f64],
    options: &RrtOptions,
) -> Result<(Vec<Vec<f64>>, PlanStats)> {
    let t0 = Instant::now();
    let checks0 = checker.checks();
    let chain = checker.chain();
    chain.check_config("start", start)?;
    chain.check_config("goal", goal)?;
    if let Some(c) = checker.contact(start) {
        // The arm already touches something (it just let go of a part, or the scene moved
        // under it): start from the nearest free configuration, as MoveIt's start-state
        // fix does; the first, short edge leaves the contact.
        let Some(free) = free_start_near(checker, start, options.rng_seed) else {
            return Err(PlannerError::InCollision { which: "start".into(), detail: c.to_string() });
        };
        let (mut path, stats) = plan(checker, &free, goal, options)?;
        path.insert(0, start.to_vec());
        return Ok((path, stats));
    }
    if let Some(c) = checker.contact(goal) {
        return Err(PlannerError::InCollision { which: "goal".into(), detail: c.to_string() });
    }
    let mut stats = PlanStats::default();
    let mut rng = Pcg64Mcg::seed_from_u64(options.rng_seed);
    let finish = |mut path: Vec<Vec<f64>>, mut stats: PlanStats, rng: &mut Pcg64Mcg| {
        stats.raw_waypoints = path.len();
        shortcut(checker, &mut path, options.shortcut_attempts, rng);
        stats.waypoints = path.len();
        blend_corners(checker, &mut path, options.blend_radius);
        stats.validity_checks = checker.checks() - checks0;
        stats.planning_time_s = t0.elapsed().as_secs_f64();
        (path, stats)
    };
    if checker.motion_valid(start, goal) {
        stats.direct = true;
        return Ok(finish(vec![start.to_vec(), goal.to_vec()], stats, &mut rng));
    }
    let ranges: Vec<(f64, f64)> = chain
        .joints
        .iter()
        .enumerate()
        .map(|(i, j)| {
            let (lo, hi) = j.sample_range();
            (lo.min(start[i]).min(goal[i]), hi.max(start[i]).max(goal[i]))
        })
        .collect();
    let mut ta = Tree::new(start.to_vec());
    let mut tb = Tree::new(goal.to_vec());
    let mut a_is_start = true;
    for it in 0..options.max_iterations {
        if t0.elapsed() > options.budget {
            break;
        }
        stats.iterations = it + 1;
        let q_rand: Vec<f64> = ranges.iter().map(|&(lo, hi)| rng.random_range(lo..=hi)).collect();
        let new_id = match extend(&mut ta, &q_rand, checker, options.step) {
            Extend::Trapped => None,
            Extend::Reached(i) | Extend::Advanced(i) => Some(i),
        };
        if let Some(new_id) = new_id {
            let target = ta.nodes[new_id].clone();
            // Connect: grow the other tree towards the new node until it arrives or is blocked.
            loop {
                match extend(&mut tb, &target, checker, options.step) {
                    Extend::Advanced(_) => continue,
                    Extend::Trapped => break,
                    Extend::Reached(b_id) => {
                        let mut from_a = ta.path_to_root(new_id);
                        from_a.reverse();
                        let from_b = tb.path_to_root(b_id);
                        // `target` appears at the end of from_a and the start of from_b.
                        from_a.extend(from_b.into_iter().skip(1));
                        if !a_is_start {
                            from_a.reverse();
                        }
                        stats.tree_nodes = ta.nodes.len() + tb.nodes.len();
                        return Ok(finish(from_a, stats, &mut rng));
                    }
                }
            }
        }
        std::mem::swap(&mut ta, &mut tb);
        a_is_start = !a_is_start;
    }
    stats.tree_nodes = ta.nodes.len() + tb.nodes.len();
    Err(PlannerError::NoPlan(format!(
        "RRT-Connect found no path in {} iterations ({} nodes, {} checks, {:.1} ms)",
        stats.iterations,
        stats.tree_nodes,
        checker.checks() - checks0,
        t0.elapsed().as_secs_f64() * 1e3
    )))
}

/// Joint-space spacing of the points of a blended corner: one per control period or less at
/// the arm's speeds, so the parameterisation's corner rule acts as a centripetal limit.
const BLEND_SPACING: f64 = 0.01;

/// Rounds the interior corners of `path` with quadratic Bezier arcs (control point the
/// corner, ends at most `radius` along each segment and never past its middle, so arcs do
/// not overlap), sampled every [`BLEND_SPACING`]. An arc that is not collision-free leaves
/// its corner sharp; between arcs the path runs on the original, checked segments.
pub fn blend_corners(checker: &CollisionChecker, path: &mut Vec<Vec<f64>>, radius: f64) {
    if path.len() < 3 || radius.is_nan() || radius <= 0.0 {
        return;
    }
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let mut out = vec![path[0].clone()];
    for i in 1..path.len() - 1 {
        let (a, w, b) = (&path[i - 1], &path[i], &path[i + 1]);
        let (la, lb) = (dist(a, w), dist(w, b));
        let r = radius.min(0.5 * la).min(0.5 * lb);
        if r < BLEND_SPACING {
            out.push(w.clone());
            continue;
        }
        let toward = |p: &[f64], l: f64| -> Vec<f64> { w.iter().zip(p).map(|(x, y)| x + (y - x) * r / l).collect() };
        let (p1, p2) = (toward(a, la), toward(b, lb));
        let n = ((2.0 * r / BLEND_SPACING).ceil() as usize).max(2);
        let arc: Vec<Vec<f64>> = (0..=n)
            .map(|k| {
                let t = k as f64 / n as f64;
                let (c0, c1, c2) = ((1.0 - t) * (1.0 - t), 2.0 * (1.0 - t) * t, t * t);
                (0..w.len()).map(|j| c0 * p1[j] + c1 * w[j] + c2 * p2[j]).collect()
            })
            .collect();
        if arc.windows(2).all(|s| checker.motion_valid(&s[0], &s[1])) {
            out.extend(arc);
        } else {
            out.push(w.clone());
        }
    }
    out.push(path[path.len() - 1].clone());
    *path = out;
}

/// Random shortcutting: join two random waypoints directly where the segment is free, then
/// drop waypoints whose neighbours see each other.
pub fn shortcut(checker: &CollisionChecker, path: &mut Vec<Vec<f64>>, attempts: usize, rng: &mut impl Rng) {
    for _ in 0..attempts {
        if path.len() <= 2 {
            break;
        }
        let i = rng.random_range(0..path.len() - 2);
        let j = rng.random_range(i + 2..path.len());
        if checker.motion_valid(&path[i], &path[j]) {
            path.drain(i + 1..j);
        }
    }
    let mut i = 0;
    while i + 2 < path.len() {
        if checker.motion_valid(&path[i], &path[i + 2]) {
            path.remove(i + 1);
        } else {
            i += 1;
        }
    }
}
