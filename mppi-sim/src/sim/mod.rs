//! The closed-loop simulator (`std`): the true system advances with sub-stepped RK4 (plus
//! optional process noise) while the controller replans every control period (50 Hz in
//! Sec. VI), and the episode's metrics are collected. [`run_episode`] is the crate's one
//! closed loop: every scenario, sweep and comparison runs through it, with MPPI on any engine
//! or MPC-DDP behind the [`Controller`] trait.
//!
//! Each control period of length `dt` (the controller's [`Controller::period`]):
//! 1. the scenario's hook updates whatever the cost needs to know about time (e.g. the rollout
//!    start time for moving obstacles);
//! 2. the controller ticks from the measured state and returns the control to hold (MPPI:
//!    Algorithm 1's iteration, or several passes; the tick's wall time is recorded);
//! 3. the plant integrates `dt` with `substeps` RK4 steps under the held `u_0`, then process
//!    noise `x += sigma sqrt(dt) eps` (per state, `eps ~ N(0, 1)`) is added;
//! 4. the state guard checks every state component against the monitor's
//!    [`state_limit`](Monitor::state_limit) (a state beyond it is a model running away, an
//!    error, even while still finite);
//! 5. the monitor scores the new true state (`q(x) dt`), checks for a crash (which ends the
//!    episode) and for the goal.
//!
//! An episode has `round(duration / dt)` control periods, which must be in
//! `1..=`[`MAX_PERIODS`]; `substeps` must be in `1..=`[`MAX_SUBSTEPS`] and `warmup_iterations`
//! at most [`MAX_WARMUP`]. Anything else is refused before a byte is allocated
//! ([`SimSettings::periods`]).

use std::cmp::Ordering;
use std::time::Instant;

use mppi_core::{Dynamics, Mppi, RolloutEngine, UpdateStatus};
use nalgebra::SVector;
use rand_core::Rng;
use rand_pcg::Pcg32;

use crate::integrate::rk4;
use crate::smoothing::PlanSmoother;

mod controller;

pub use controller::{Controller, MppiController, Passes, Tick};

/// The most control periods of an episode: 1,000,000 (5.6 hours at 50 Hz). Each period stores a
/// state, a control and four numbers, so the episode's record stays under about 1 GB for the
/// largest state here (the 9-vehicle team, 144 states).
pub const MAX_PERIODS: usize = 1_000_000;
/// The most RK4 sub-steps per control period: 1000 (20 us at 50 Hz) resolves every model here;
/// more only multiplies the run time.
pub const MAX_SUBSTEPS: usize = 1000;
/// The most warm-up iterations: 10,000 (a converged plan needs tens).
pub const MAX_WARMUP: usize = 10_000;
/// The most optimisation iterations per control period: 64.
pub const MAX_ITERATIONS: usize = 64;
/// The default [`Monitor::state_limit`]: 1e6 in the models' SI units (m, rad, m/s, rad/s, rpm).
/// No platform here reaches it (a cart 1000 km away, a pole at 1e6 rad/s); a state beyond it has
/// run away.
pub const STATE_LIMIT: f64 = 1e6;

/// Why [`SimSettings`] cannot be run with a control period.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SettingsError {
    /// The field at fault: `duration`, `substeps`, `warmup_iterations` or `iterations`.
    pub field: &'static str,
    /// What is wrong, with the allowed range.
    pub message: String,
}

impl std::fmt::Display for SettingsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

impl std::error::Error for SettingsError {}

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
    /// Warm-up calls of the controller ([`Controller::warm_up`]) from the initial state before
    /// the first control.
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

/// A number for messages: plain when moderate, in exponent form when tiny or huge (`1e-30`, not
/// thirty zeros).
pub fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e9).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

impl SimSettings {
    /// The number of control periods, `round(duration / dt)`, once every setting is in range.
    pub fn periods(&self, dt: f64) -> Result<usize, SettingsError> {
        let err = |field, message: String| Err(SettingsError { field, message });
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return err(
                "duration",
                format!("{} s: must be positive and finite", num(self.duration)),
            );
        }
        if !(dt.is_finite() && dt > 0.0) {
            return err(
                "duration",
                format!("the control period dt = {} s is not positive", num(dt)),
            );
        }
        let periods = (self.duration / dt).round();
        if !(periods >= 1.0 && periods <= MAX_PERIODS as f64) {
            let count = if periods < 1.0 {
                "rounds to 0 control periods".to_string()
            } else {
                format!("is {periods:e} control periods")
            };
            return err(
                "duration",
                format!(
                    "duration / dt = {} s / {} s {count}; allowed 1..={MAX_PERIODS} periods \
                     (duration in [{}, {}] s at this dt)",
                    num(self.duration),
                    num(dt),
                    num(dt / 2.0),
                    num(dt * MAX_PERIODS as f64)
                ),
            );
        }
        if !(1..=MAX_SUBSTEPS).contains(&self.substeps) {
            return err(
                "substeps",
                format!("{}: allowed 1..={MAX_SUBSTEPS}", self.substeps),
            );
        }
        if self.warmup_iterations > MAX_WARMUP {
            return err(
                "warmup_iterations",
                format!("{}: allowed 0..={MAX_WARMUP}", self.warmup_iterations),
            );
        }
        Ok(periods as usize)
    }
}

/// What a scenario reports about the true state.
pub trait Monitor<const NX: usize> {
    /// The state guard: the largest magnitude any state component may reach (default
    /// [`STATE_LIMIT`]); beyond it the episode stops with [`SimError::StateGuard`].
    fn state_limit(&self) -> f64 {
        STATE_LIMIT
    }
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
    /// Control chatter: the mean of `|u_{k+1,j} - u_{k,j}| / dt` over consecutive periods and
    /// channels (0 with fewer than two periods).
    pub chatter: f64,
    /// The mean effective sample size of the updates that were not degenerate.
    pub mean_effective_samples: f64,
    /// The geometric mean of the weights' temperature over those updates.
    pub mean_temperature: f64,
    /// The mean over those updates of each one's smallest rollout cost `S~`.
    pub mean_min_rollout_cost: f64,
    /// The mean over those updates of each one's mean finite rollout cost `S~`.
    pub mean_rollout_cost: f64,
}

/// One control period's optimisation, the same in every closed loop of the crate: `iterations`
/// passes of the controller (each with its own noise, [`Mppi::improve_pass`]), then the
/// Savitzky-Golay smoothing of the plan. The status is the last pass's; the caller shifts the
/// plan ([`Mppi::advance`]).
pub fn optimise<E, const NX: usize, const NU: usize, const N: usize>(
    mppi: &mut Mppi<f64, NX, NU, N>,
    engine: &mut E,
    x: &SVector<f64, NX>,
    t: f64,
    iterations: usize,
    smoother: Option<&PlanSmoother>,
) -> Result<UpdateStatus<f64>, E::Error>
where
    E: RolloutEngine<f64, NX, NU, N> + ?Sized,
{
    let mut status = mppi.improve(engine, x, t)?;
    for pass in 1..iterations {
        let pass = u16::try_from(pass).unwrap_or(u16::MAX);
        status = mppi.improve_pass(engine, x, t, pass)?;
    }
    if let Some(smoother) = smoother {
        let mut plan = *mppi.plan();
        if smoother.apply(&mut plan) {
            mppi.set_plan(plan);
        }
    }
    Ok(status)
}

/// [`Metrics::chatter`] of a control sequence.
pub fn chatter<const NU: usize>(controls: &[SVector<f64, NU>], dt: f64) -> f64 {
    let pairs = controls.len().saturating_sub(1) * NU;
    if pairs == 0 {
        return 0.0;
    }
    let sum: f64 = controls.windows(2).map(|w| (w[1] - w[0]).abs().sum()).sum();
    sum / (pairs as f64 * dt)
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
    /// Effective sample size of each update (of the period's last iteration).
    pub effective_samples: Vec<f64>,
    /// The weights' temperature of each update (0 when degenerate).
    pub temperatures: Vec<f64>,
    /// The smallest rollout cost `S~` of each update.
    pub min_costs: Vec<f64>,
    /// The mean finite rollout cost `S~` of each update.
    pub mean_costs: Vec<f64>,
    /// The summary.
    pub metrics: Metrics,
}

/// Why an episode stopped early with an error.
#[derive(Clone, Debug, PartialEq)]
pub enum SimError<E> {
    /// The controller failed a tick: its rollout engine failed an iteration (e.g. the GPU
    /// device was lost), or MPC-DDP's solver refused its input.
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
    /// A state component passed the monitor's state guard ([`Monitor::state_limit`]).
    StateGuard {
        /// Control period in which it was detected (0-based).
        step: usize,
        /// Simulated time \[s\].
        time: f64,
        /// Index of the state component.
        index: usize,
        /// Its value.
        value: f64,
        /// The guard.
        limit: f64,
    },
    /// The settings cannot be run ([`SimSettings::periods`]); nothing was simulated.
    Settings(SettingsError),
}

impl<E: std::fmt::Display> std::fmt::Display for SimError<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SimError::Engine { step, time, error } => write!(
                f,
                "the controller failed at step {step} (t = {time:.3} s): {error}; episode \
                 stopped (after a rollout engine's error, --on-engine-error fallback continues \
                 on the CPU engine)"
            ),
            SimError::NonFinite { step, time, what } => write!(
                f,
                "{what} at step {step} (t = {time:.3} s); episode stopped"
            ),
            SimError::StateGuard {
                step,
                time,
                index,
                value,
                limit,
            } => write!(
                f,
                "the true state ran away: x[{index}] = {value:e} is past the state guard \
                 |x| <= {limit:e} at step {step} (t = {time:.3} s); episode stopped"
            ),
            SimError::Settings(e) => write!(f, "the episode cannot be run: {e}"),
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

/// Runs one closed-loop episode from `x0`: the one closed loop of the crate.
///
/// `controller` ticks once per control period (its [`Controller::period`]);
/// `before_replan(controller, t, x)` runs before each tick with the measured state (scenarios
/// use it to date time-varying costs and to move waypoints, through the controller's engine
/// or cost).
pub fn run_episode<P, C, M, const NX: usize, const NU: usize>(
    plant: &P,
    controller: &mut C,
    monitor: &M,
    x0: &SVector<f64, NX>,
    settings: &SimSettings,
    mut before_replan: impl FnMut(&mut C, f64, &SVector<f64, NX>),
) -> Result<Episode<NX, NU>, SimError<C::Error>>
where
    P: Dynamics<f64, NX, NU> + ?Sized,
    C: Controller<NX, NU> + ?Sized,
    M: Monitor<NX> + ?Sized,
{
    let dt = controller.period();
    let steps = settings.periods(dt).map_err(SimError::Settings)?;
    let limit = monitor.state_limit();
    let mut rng = Pcg32::new(settings.noise_seed, 0x5eed);
    let sqrt_dt = dt.sqrt();

    let mut ep = Episode {
        times: Vec::with_capacity(steps + 1),
        states: Vec::with_capacity(steps + 1),
        controls: Vec::with_capacity(steps),
        running_costs: Vec::with_capacity(steps),
        compute_s: Vec::with_capacity(steps),
        effective_samples: Vec::with_capacity(steps),
        temperatures: Vec::with_capacity(steps),
        min_costs: Vec::with_capacity(steps),
        mean_costs: Vec::with_capacity(steps),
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
            chatter: 0.0,
            mean_effective_samples: 0.0,
            mean_min_rollout_cost: 0.0,
            mean_rollout_cost: 0.0,
            mean_temperature: 0.0,
        },
    };
    let mut x = *x0;
    ep.times.push(0.0);
    ep.states.push(x);

    before_replan(controller, 0.0, &x);
    for _ in 0..settings.warmup_iterations {
        controller
            .warm_up(&x, 0.0)
            .map_err(|error| SimError::Engine {
                step: 0,
                time: 0.0,
                error,
            })?;
    }

    for k in 0..steps {
        let t = k as f64 * dt;
        before_replan(controller, t, &x);
        let start = Instant::now();
        let out = controller.tick(&x, t).map_err(|error| SimError::Engine {
            step: k,
            time: t,
            error,
        })?;
        ep.compute_s.push(start.elapsed().as_secs_f64());
        // A controller without a weighting (MPC-DDP) reports NaN, which no mean counts.
        let status = out.status.as_ref();
        let report = |f: fn(&UpdateStatus<f64>) -> f64| status.map_or(f64::NAN, f);
        ep.effective_samples.push(report(|s| s.effective_samples));
        ep.temperatures.push(report(|s| s.temperature));
        ep.min_costs.push(report(|s| s.min_cost));
        ep.mean_costs.push(report(|s| s.mean_cost));
        if let Some(status) = status.filter(|s| s.degenerate) {
            ep.metrics.degenerate_updates += 1;
            // Every rollout non-finite: the model blew up along all of them, and the plan can
            // no longer improve; going on would only fly the stale plan.
            if status.rollouts > 0 && status.non_finite == status.rollouts {
                return Err(SimError::NonFinite {
                    step: k,
                    time: t,
                    what: format!(
                        "the controller's update was degenerate: all {} rollout costs were \
                         non-finite (the model's state blew up)",
                        status.rollouts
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
        // Incomparable (a NaN limit) counts as past the guard.
        let past = |v: &f64| matches!(v.abs().partial_cmp(&limit), None | Some(Ordering::Greater));
        if let Some((index, value)) = x.iter().enumerate().find(|(_, v)| past(v)) {
            return Err(SimError::StateGuard {
                step: k,
                time: t_next,
                index,
                value: *value,
                limit,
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
    // At least one period ran (`periods >= 1`, and every early exit comes after a push).
    m.mean_cost = m.total_cost / (m.steps.max(1) as f64 * dt);
    m.success = m.time_to_goal.is_some() && !m.crashed;
    m.chatter = chatter(&ep.controls, dt);
    // Degenerate updates report a temperature of 0, a controller without a weighting NaN: they
    // take no part in these means.
    let live: Vec<[f64; 4]> = ep
        .effective_samples
        .iter()
        .zip(&ep.temperatures)
        .zip(ep.min_costs.iter().zip(&ep.mean_costs))
        .filter(|((_, tau), _)| **tau > 0.0)
        .map(|((e, tau), (lo, mean))| [*e, tau.ln(), *lo, *mean])
        .collect();
    if !live.is_empty() {
        let n = live.len() as f64;
        let mean = |j: usize| live.iter().map(|v| v[j]).sum::<f64>() / n;
        m.mean_effective_samples = mean(0);
        m.mean_temperature = mean(1).exp();
        m.mean_min_rollout_cost = mean(2);
        m.mean_rollout_cost = mean(3);
    }
    if !ep.compute_s.is_empty() {
        m.mean_compute_ms = 1e3 * ep.compute_s.iter().sum::<f64>() / ep.compute_s.len() as f64;
        m.max_compute_ms = 1e3 * ep.compute_s.iter().copied().fold(0.0, f64::max);
    }
    Ok(ep)
}

#[cfg(test)]
mod tests;
