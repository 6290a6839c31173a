//! Inverse kinematics: damped least squares (Levenberg-Marquardt with an adaptive damping) with
//! joint limits, seeded random restarts and a time budget.
//!
//! Each attempt iterates `dq = J^T (J J^T + lambda I)^-1 e` from its start, clamps the iterate
//! into the joint limits, keeps a step only if it lowers the pose error (else raises lambda),
//! and gives up when lambda explodes or the iteration cap is hit. The first attempt starts at
//! the caller's seed configuration; later ones at configurations drawn from a PCG generator
//! seeded by `rng_seed`, so the sequence of attempts is fixed for a seed: the answer is
//! deterministic whenever it is found within the budget (and always with `max_attempts` and
//! no time budget).

use std::time::{Duration, Instant};

use nalgebra::{DVector, Isometry3, Matrix6, Matrix6xX, Vector6};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use crate::error::{PlannerError, Result};
use crate::robot::{Chain, pose_error};

/// How hard IK tries.
#[derive(Debug, Clone)]
pub struct IkOptions {
    /// Largest position error accepted, metres.
    pub tolerance_m: f64,
    /// Largest rotation error accepted, radians.
    pub tolerance_rad: f64,
    /// Wall-clock budget for the whole solve (None = no limit; then `max_attempts` bounds it).
    pub budget: Option<Duration>,
    /// Most attempts (seed + restarts).
    pub max_attempts: usize,
    /// Iterations per attempt. Short by default: a converging attempt needs only a few, and a
    /// stalled one (pinned at a limit, in a local minimum) is better restarted than iterated.
    pub max_iterations: usize,
    /// Seed of the restart generator.
    pub rng_seed: u64,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions {
            tolerance_m: 1e-5,
            tolerance_rad: 1e-5,
            budget: Some(Duration::from_millis(5)),
            max_attempts: 10_000,
            max_iterations: 15,
            rng_seed: 0,
        }
    }
}

/// A solution and how it was found.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolution {
    pub q: Vec<f64>,
    pub position_error_m: f64,
    pub rotation_error_rad: f64,
    /// Attempts made (1 = the seed attempt converged).
    pub attempts: usize,
    /// Iterations over all attempts.
    pub iterations: usize,
}

const LAMBDA_START: f64 = 1e-4;
const LAMBDA_MIN: f64 = 1e-12;
const LAMBDA_MAX: f64 = 1e3;
/// Largest joint change per iteration, rad or m: keeps a far-off linearisation from flinging
/// the iterate across the workspace.
const MAX_STEP: f64 = 0.6;

/// A reusable solver for one chain (holds its scratch matrices).
#[derive(Debug, Clone)]
pub struct IkSolver {
    chain: Chain,
    jac: Matrix6xX<f64>,
}

impl IkSolver {
    pub fn new(chain: Chain) -> Self {
        let dof = chain.dof();
        IkSolver { chain, jac: Matrix6xX::zeros(dof) }
    }

    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Solves for `base_from_tip = target`, starting at `seed` (or a random configuration).
    pub fn solve(&mut self, target: &Isometry3<f64>, seed: Option<&[f64]>, options: &IkOptions) -> Result<IkSolution> {
        self.solve_accepting(target, seed, options, |_| true)
    }

    /// As [`IkSolver::solve`], but a converged configuration counts only if `accept` says so
    /// (e.g. collision-free); otherwise the search restarts.
    pub fn solve_accepting(
        &mut self,
        target: &Isometry3<f64>,
        seed: Option<&[f64]>,
        options: &IkOptions,
        mut accept: impl FnMut(&[f64]) -> bool,
    ) -> Result<IkSolution> {
        let dof = self.chain.dof();
        if let Some(s) = seed {
            self.chain.check_config("seed", s)?;
        }
        let start = Instant::now();
        let deadline = options.budget.map(|b| start + b);
        let mut rng = Pcg64Mcg::seed_from_u64(options.rng_seed);
        let mut iterations = 0;
        let mut q = vec![0.0; dof];
        let mut q_new = vec![0.0; dof];
        for attempt in 0..options.max_attempts.max(1) {
            match (attempt, seed) {
                (0, Some(s)) => q.copy_from_slice(s),
                _ => q = self.chain.random_config(&mut rng),
            }
            let mut e = pose_error(&self.chain.fk(&q), target);
            let mut cost = e.norm_squared();
            let mut lambda = LAMBDA_START;
            for _ in 0..options.max_iterations {
                if converged(&e, options) {
                    break;
                }
                if deadline.is_some_and(|d| Instant::now() >= d) {
                    return Err(budget_spent(attempt + 1, iterations, start));
                }
                iterations += 1;
                let fk = self.chain.fk_full(&q);
                self.chain.jacobian_into(&fk, &mut self.jac);
                let jjt: Matrix6<f64> = &self.jac * self.jac.transpose();
                let mut improved = false;
                while lambda <= LAMBDA_MAX {
                    let a = jjt + Matrix6::identity() * lambda;
                    let Some(chol) = a.cholesky() else {
                        lambda *= 10.0;
                        continue;
                    };
                    let y: Vector6<f64> = chol.solve(&e);
                    let mut dq: DVector<f64> = self.jac.transpose() * y;
                    let amax = dq.amax();
                    if amax > MAX_STEP {
                        dq *= MAX_STEP / amax;
                    }
                    for i in 0..dof {
                        q_new[i] = q[i] + dq[i];
                    }
                    self.chain.clamp(&mut q_new);
                    let e_new = pose_error(&self.chain.fk(&q_new), target);
                    let c_new = e_new.norm_squared();
                    if c_new < cost {
                        std::mem::swap(&mut q, &mut q_new);
                        e = e_new;
                        cost = c_new;
                        lambda = (lambda * 0.1).max(LAMBDA_MIN);
                        improved = true;
                        break;
                    }
                    lambda *= 10.0;
                }
                if !improved {
                    break;
                }
            }
            if converged(&e, options) && accept(&q) {
                return Ok(IkSolution {
                    position_error_m: e.fixed_rows::<3>(0).norm(),
                    rotation_error_rad: e.fixed_rows::<3>(3).norm(),
                    q,
                    attempts: attempt + 1,
                    iterations,
                });
            }
            if deadline.is_some_and(|d| Instant::now() >= d) {
                return Err(budget_spent(attempt + 1, iterations, start));
            }
        }
        Err(PlannerError::NoIkSolution(format!(
            "{} attempts, {iterations} iterations, {:.3} ms",
            options.max_attempts,
            start.elapsed().as_secs_f64() * 1e3
        )))
    }
}

fn converged(e: &Vector6<f64>, o: &IkOptions) -> bool {
    e.fixed_rows::<3>(0).norm() <= o.tolerance_m && e.fixed_rows::<3>(3).norm() <= o.tolerance_rad
}

fn budget_spent(attempts: usize, iterations: usize, start: Instant) -> PlannerError {
    PlannerError::NoIkSolution(format!(
        "time budget spent after {attempts} attempts, {iterations} iterations, {:.3} ms",
        start.elapsed().as_secs_f64() * 1e3
    ))
}
