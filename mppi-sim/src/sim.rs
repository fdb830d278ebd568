//! The closed-loop simulator (`std`): the true system advances with sub-stepped RK4 (plus
//! optional process noise) while the controller replans every control period (50 Hz in
//! Sec. VI), and the episode's metrics are collected.
//!
//! Each control period of length `dt`:
//! 1. the scenario's hook updates whatever the cost needs to know about time (e.g. the rollout
//!    start time for moving obstacles);
//! 2. the controller runs one MPPI iteration from the measured state and returns `u_0`
//!    (Algorithm 1; the per-iteration wall time is recorded);
//! 3. the plant integrates `dt` with `substeps` RK4 steps under the held `u_0`, then process
//!    noise `x += sigma sqrt(dt) eps` (per state, `eps ~ N(0, 1)`) is added;
//! 4. the monitor scores the new true state (`q(x) dt`), checks for a crash (which ends the
//!    episode) and for the goal.

use std::time::Instant;

use mppi_core::{Dynamics, Mppi, RolloutEngine};
use nalgebra::SVector;
use rand_core::Rng;
use rand_pcg::Pcg32;

use crate::integrate::rk4;

/// How an episode is run.
#[derive(Clone, Debug, PartialEq)]
pub struct SimSettings {
    /// Episode length \[s\].
    pub duration: f64,
    /// RK4 sub-steps per control period.
    pub substeps: usize,
    /// Process-noise standard deviation per state \[unit / sqrt(s)\]; empty = none.
    pub process_noise: Vec<f64>,
    /// Seed of the process noise.
    pub noise_seed: u64,
    /// Extra optimisation passes from the initial state before the first control.
    pub warmup_iterations: usize,
    /// End the episode when the goal is reached.
    pub stop_at_goal: bool,
}

impl Default for SimSettings {
    fn default() -> Self {
        Self {
            duration: 10.0,
            substeps: 10,
            process_noise: Vec::new(),
            noise_seed: 0,
            warmup_iterations: 0,
            stop_at_goal: false,
        }
    }
}

/// What a scenario reports about the true state.
pub trait Monitor<const NX: usize> {
    /// The task's running cost `q(x)` at time `t`, per unit time (the episode cost sums
    /// `q dt`).
    fn cost(&self, x: &SVector<f64, NX>, t: f64) -> f64;
    /// Whether the true system has crashed (the episode ends).
    fn crashed(&self, x: &SVector<f64, NX>, t: f64) -> bool {
        let _ = (x, t);
        false
    }
    /// Whether the goal is reached.
    fn reached(&self, x: &SVector<f64, NX>, t: f64) -> bool {
        let _ = (x, t);
        false
    }
}

/// The summary of an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Metrics {
    /// `sum q(x_k) dt` over the episode.
    pub total_cost: f64,
    /// `total_cost / simulated time`: the average running cost (Fig. 2's axis).
    pub mean_cost: f64,
    /// First time the goal was reached \[s\].
    pub time_to_goal: Option<f64>,
    /// Whether the true system crashed.
    pub crashed: bool,
    /// Reached the goal without crashing.
    pub success: bool,
    /// Control periods simulated.
    pub steps: usize,
    /// Mean wall time of one controller iteration \[ms\].
    pub mean_compute_ms: f64,
    /// Largest wall time of one controller iteration \[ms\].
    pub max_compute_ms: f64,
    /// Iterations whose update was degenerate (no finite rollout).
    pub degenerate_updates: usize,
}

/// Everything recorded in an episode (`steps + 1` states, `steps` of everything else).
#[derive(Clone, Debug, PartialEq)]
pub struct Episode<const NX: usize, const NU: usize> {
    /// Time of each state \[s\].
    pub times: Vec<f64>,
    /// True states, starting with the initial one.
    pub states: Vec<SVector<f64, NX>>,
    /// The control applied during each period.
    pub controls: Vec<SVector<f64, NU>>,
    /// `q` of the state reached at the end of each period.
    pub running_costs: Vec<f64>,
    /// Wall time of each controller iteration \[s\].
    pub compute_s: Vec<f64>,
    /// Effective sample size of each update.
    pub effective_samples: Vec<f64>,
    /// The summary.
    pub metrics: Metrics,
}

/// Why an episode stopped early with an error.
#[derive(Clone, Debug, PartialEq)]
pub enum SimError<E> {
    /// The engine failed an iteration (e.g. the GPU device was lost).
    Engine {
        /// Control period in which it failed (0-based; warm-up iterations count as 0).
        step: usize,
        /// Simulated time \[s\].
        time: f64,
        /// The engine's error.
        error: E,
    },
    /// The true state or every rollout's cost became non-finite (a model blowing up).
    NonFinite {
        /// Control period in which it was detected (0-based).
        step: usize,
        /// Simulated time \[s\].
        time: f64,
        /// What was non-finite.
        what: String,
    },
}

impl<E: std::fmt::Display> std::fmt::Display for SimError<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SimError::Engine { step, time, error } => write!(
                f,
                "the rollout engine failed at step {step} (t = {time:.3} s): {error}; \
                 episode stopped (--on-engine-error fallback continues on the CPU engine)"
            ),
            SimError::NonFinite { step, time, what } => write!(
                f,
                "{what} at step {step} (t = {time:.3} s); episode stopped"
            ),
        }
    }
}

impl<E: std::fmt::Debug + std::fmt::Display> std::error::Error for SimError<E> {}

/// A standard normal by Box-Muller from two 32-bit draws.
fn normal(rng: &mut Pcg32) -> f64 {
    let u1 = (f64::from(rng.next_u32()) + 1.0) / 4_294_967_296.0;
    let u2 = f64::from(rng.next_u32()) / 4_294_967_296.0;
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Runs one closed-loop episode from `x0`.
///
/// `engine` performs the controller's iterations; `before_replan(engine, t, x)` runs before
/// each one with the measured state (scenarios use it to date time-varying costs and to move
/// waypoints). The controller's `dt` is the control
/// period.
#[allow(clippy::too_many_arguments)]
pub fn run_episode<P, E, M, const NX: usize, const NU: usize, const N: usize>(
    plant: &P,
    mppi: &mut Mppi<f64, NX, NU, N>,
    engine: &mut E,
    monitor: &M,
    x0: &SVector<f64, NX>,
    settings: &SimSettings,
    mut before_replan: impl FnMut(&mut E, f64, &SVector<f64, NX>),
) -> Result<Episode<NX, NU>, SimError<E::Error>>
where
    P: Dynamics<f64, NX, NU> + ?Sized,
    E: RolloutEngine<f64, NX, NU, N> + ?Sized,
    M: Monitor<NX> + ?Sized,
{
    let dt = mppi.config().params().dt;
    let steps = (settings.duration / dt).round().max(0.0) as usize;
    let mut rng = Pcg32::new(settings.noise_seed, 0x5eed);
    let sqrt_dt = dt.sqrt();

    let mut ep = Episode {
        times: Vec::with_capacity(steps + 1),
        states: Vec::with_capacity(steps + 1),
        controls: Vec::with_capacity(steps),
        running_costs: Vec::with_capacity(steps),
        compute_s: Vec::with_capacity(steps),
        effective_samples: Vec::with_capacity(steps),
        metrics: Metrics {
            total_cost: 0.0,
            mean_cost: 0.0,
            time_to_goal: None,
            crashed: false,
            success: false,
            steps: 0,
            mean_compute_ms: 0.0,
            max_compute_ms: 0.0,
            degenerate_updates: 0,
        },
    };
    let mut x = *x0;
    ep.times.push(0.0);
    ep.states.push(x);

    before_replan(engine, 0.0, &x);
    for _ in 0..settings.warmup_iterations {
        mppi.improve(engine, &x, 0.0)
            .map_err(|error| SimError::Engine {
                step: 0,
                time: 0.0,
                error,
            })?;
    }

    for k in 0..steps {
        let t = k as f64 * dt;
        before_replan(engine, t, &x);
        let start = Instant::now();
        let out = mppi.step(engine, &x, t).map_err(|error| SimError::Engine {
            step: k,
            time: t,
            error,
        })?;
        ep.compute_s.push(start.elapsed().as_secs_f64());
        ep.effective_samples.push(out.status.effective_samples);
        if out.status.degenerate {
            ep.metrics.degenerate_updates += 1;
            // Every rollout non-finite: the model blew up along all of them, and the plan can
            // no longer improve; going on would only fly the stale plan.
            if out.status.rollouts > 0 && out.status.non_finite == out.status.rollouts {
                return Err(SimError::NonFinite {
                    step: k,
                    time: t,
                    what: format!(
                        "the controller's update was degenerate: all {} rollout costs were \
                         non-finite (the model's state blew up)",
                        out.status.rollouts
                    ),
                });
            }
        }
        if !out.control.iter().all(|u| u.is_finite()) {
            return Err(SimError::NonFinite {
                step: k,
                time: t,
                what: format!(
                    "the controller returned a non-finite control {:?}",
                    out.control.as_slice()
                ),
            });
        }

        x = rk4(plant, &x, &out.control, t, dt, settings.substeps);
        for (xi, sigma) in x.iter_mut().zip(settings.process_noise.iter()) {
            if *sigma != 0.0 {
                *xi += sigma * sqrt_dt * normal(&mut rng);
            }
        }
        let t_next = t + dt;
        if !x.iter().all(|v| v.is_finite()) {
            return Err(SimError::NonFinite {
                step: k,
                time: t_next,
                what: format!("the true state became non-finite: x = {:?}", x.as_slice()),
            });
        }
        let q = monitor.cost(&x, t_next);
        ep.metrics.total_cost += q * dt;
        ep.times.push(t_next);
        ep.states.push(x);
        ep.controls.push(out.control);
        ep.running_costs.push(q);
        ep.metrics.steps = k + 1;

        if monitor.crashed(&x, t_next) {
            ep.metrics.crashed = true;
            break;
        }
        if ep.metrics.time_to_goal.is_none() && monitor.reached(&x, t_next) {
            ep.metrics.time_to_goal = Some(t_next);
            if settings.stop_at_goal {
                break;
            }
        }
    }

    let m = &mut ep.metrics;
    let simulated = m.steps as f64 * dt;
    m.mean_cost = if simulated > 0.0 {
        m.total_cost / simulated
    } else {
        0.0
    };
    m.success = m.time_to_goal.is_some() && !m.crashed;
    if !ep.compute_s.is_empty() {
        m.mean_compute_ms = 1e3 * ep.compute_s.iter().sum::<f64>() / ep.compute_s.len() as f64;
        m.max_compute_ms = 1e3 * ep.compute_s.iter().copied().fold(0.0, f64::max);
    }
    Ok(ep)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::costs::cartpole::CartPoleCost;
    use crate::models::cartpole::CartPoleVelocity;
    use mppi_core::{MppiParams, ReferenceEngine};

    struct Swing(CartPoleCost<f64>);
    impl Monitor<4> for Swing {
        fn cost(&self, x: &SVector<f64, 4>, _t: f64) -> f64 {
            self.0.q(x.x, x.y, x.z, x.w)
        }
        fn reached(&self, x: &SVector<f64, 4>, _t: f64) -> bool {
            (x.y - std::f64::consts::PI).abs() < 0.3
        }
    }

    #[test]
    fn hanging_pole_with_no_exploration_costs_about_2000_per_second() {
        // nu = 1 with the paper's natural noise does not swing up (Sec. VI.A): cost ~ 2000
        // (the pole rocks a little, hence the 10% band).
        let model = CartPoleVelocity::<f64>::default();
        let cost = CartPoleCost::<f64>::default();
        let params = MppiParams::<f64, 1>::isotropic(1e-4, 1.0, 0.02, 20, 0.01);
        let mut mppi = Mppi::<f64, 4, 1, 10>::new(params).unwrap();
        let mut engine = ReferenceEngine::new(model, cost);
        let settings = SimSettings {
            duration: 1.0,
            ..SimSettings::default()
        };
        let ep = run_episode(
            &model,
            &mut mppi,
            &mut engine,
            &Swing(cost),
            &SVector::zeros(),
            &settings,
            |_, _, _| {},
        )
        .unwrap();
        assert_eq!(ep.metrics.steps, 50);
        assert_eq!(ep.states.len(), 51);
        assert!(
            (ep.metrics.mean_cost - 2000.0).abs() < 200.0,
            "{}",
            ep.metrics.mean_cost
        );
        assert!(!ep.metrics.success);
        assert!((ep.metrics.total_cost - ep.running_costs.iter().sum::<f64>() * 0.02).abs() < 1e-9);
    }

    #[test]
    fn process_noise_is_seeded_and_applied_per_state() {
        let model = CartPoleVelocity::<f64>::default();
        let cost = CartPoleCost::<f64>::default();
        let params = MppiParams::<f64, 1>::isotropic(1e-4, 1.0, 0.02, 4, 0.01);
        let settings = SimSettings {
            duration: 0.2,
            process_noise: vec![0.0, 0.0, 0.5, 0.0],
            noise_seed: 3,
            ..SimSettings::default()
        };
        let run = || {
            let mut mppi = Mppi::<f64, 4, 1, 5>::new(params).unwrap();
            let mut engine = ReferenceEngine::new(model, cost);
            run_episode(
                &model,
                &mut mppi,
                &mut engine,
                &Swing(cost),
                &SVector::zeros(),
                &settings,
                |_, _, _| {},
            )
            .unwrap()
        };
        let (a, b) = (run(), run());
        assert_eq!(a.states, b.states);
        let last = a.states.last().unwrap();
        assert!(last.z.abs() > 1e-4, "noise on p_dot should show");
    }
}
