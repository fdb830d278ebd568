//! The receding-horizon controller (Algorithm 1), with an all-in-one step and a split API for
//! offloaded sampling.
//!
//! All in one: [`Mppi::step`] runs an engine's iteration, returns `u_0` and shifts.
//!
//! Split (the firmware keeps the plan, a host does the rollouts):
//! 1. [`Mppi::begin`] returns the [`Ticket`] `(seed, iteration)` to send with the state and plan;
//! 2. [`Mppi::feed_total`] / [`Mppi::feed_cost_to_go`] take rollout costs back in any order, and
//!    regenerate each rollout's perturbations from the seed, so the noise never crosses the link;
//! 3. [`Mppi::finish`] applies the update; [`Mppi::advance`] executes `u_0` and shifts.
//!
//! `feed_total` and `feed_cost_to_go` trust the caller to feed each index at most once per
//! iteration (tracking up to `2^32 - 1` indices would need memory the core does not have). A
//! caller whose indices come from outside, e.g. a link, uses [`Mppi::feed_total_once`] /
//! [`Mppi::feed_cost_to_go_once`] with a [`FeedSet`] it sizes for its `K`: a repeated index is
//! refused with [`FeedError::Duplicate`] and counted, never accumulated twice.
//!
//! If a host's answer never comes, calling [`Mppi::advance`] without `finish` keeps flying the
//! shifted plan. Both paths give the same plan for the same seed and rollout order.

use nalgebra::SVector;

use crate::noise::{NoiseSource, PerturbationStream, SeededNoise};
use crate::update::{
    Accumulator, CostRange, TemperatureFit, effective_samples_at, fit_temperature,
};
use crate::{
    Config, FeedError, MppiParams, ParamError, Plan, Real, RolloutEngine, UpdateStatus, Weighting,
};

/// What the sampling side needs to reproduce an iteration's noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Ticket {
    /// The noise seed.
    pub seed: u64,
    /// The iteration counter (also the plan version the costs must be computed against).
    pub iteration: u64,
    /// The number of rollouts `K`.
    pub rollouts: u32,
}

/// The outcome of one control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput<T: Real, const NU: usize> {
    /// The control to send to the actuators, `u_0` (Algorithm 1 line 16).
    pub control: SVector<T, NU>,
    /// How the update ended.
    pub status: UpdateStatus<T>,
}

/// An MPPI controller with `NX` states, `NU` controls and horizon `N`.
#[derive(Clone, Debug)]
pub struct Mppi<T: Real, const NX: usize, const NU: usize, const N: usize> {
    config: Config<T, NU>,
    plan: Plan<T, NU, N>,
    iteration: u64,
    acc: Accumulator<T, NU, N>,
    /// Counts `begin` calls, so that a [`FeedSet`] knows when its indices are from an older
    /// accumulation.
    feed_epoch: u64,
}

impl<T: Real, const NX: usize, const NU: usize, const N: usize> Mppi<T, NX, NU, N> {
    /// A controller with a plan of `u_init` everywhere.
    pub fn new(params: MppiParams<T, NU>) -> Result<Self, ParamError> {
        let config = params.validate(N)?;
        Ok(Self {
            plan: Plan::filled(params.u_init),
            iteration: 0,
            acc: Accumulator::for_config(&config),
            config,
            feed_epoch: 0,
        })
    }

    /// The validated configuration.
    pub fn config(&self) -> &Config<T, NU> {
        &self.config
    }

    /// Changes the exploration factor `nu` from the next iteration on.
    pub fn set_nu(&mut self, nu: T) -> Result<(), ParamError> {
        self.config.set_nu(nu)
    }

    /// The current plan.
    pub fn plan(&self) -> &Plan<T, NU, N> {
        &self.plan
    }

    /// Replaces the plan (clamped into the bounds; non-finite entries become `u_init`).
    pub fn set_plan(&mut self, plan: Plan<T, NU, N>) {
        let u_init = self.config.params().u_init;
        for (dst, src) in self.plan.iter_mut().zip(plan.iter()) {
            *dst = if src.iter().all(|v| v.is_finite()) {
                self.config.clamp(src)
            } else {
                u_init
            };
        }
    }

    /// The iteration counter: how many times the plan has been shifted.
    pub fn iteration(&self) -> u64 {
        self.iteration
    }

    /// One full control step: the engine's iteration from state `x0` at time `t0`, then `u_0`
    /// is returned and the plan shifted. The engine's plan passes the check of
    /// [`improve`](Self::improve) first.
    pub fn step<E>(
        &mut self,
        engine: &mut E,
        x0: &SVector<T, NX>,
        t0: T,
    ) -> Result<StepOutput<T, NU>, E::Error>
    where
        E: RolloutEngine<T, NX, NU, N> + ?Sized,
    {
        let status = self.improve(engine, x0, t0)?;
        Ok(StepOutput {
            control: self.advance(),
            status,
        })
    }

    /// Runs the engine's iteration without executing or shifting (e.g. several optimisation
    /// passes from the same state before the first control, as a warm-up).
    ///
    /// Whatever the engine, its plan replaces the old one only if the update was not degenerate
    /// and every entry is finite and inside `[u_min, u_max]`. Otherwise the old plan stays and
    /// the status is degenerate; on an engine error the old plan stays too.
    pub fn improve<E>(
        &mut self,
        engine: &mut E,
        x0: &SVector<T, NX>,
        t0: T,
    ) -> Result<UpdateStatus<T>, E::Error>
    where
        E: RolloutEngine<T, NX, NU, N> + ?Sized,
    {
        self.improve_at(engine, x0, t0, self.iteration)
    }

    /// [`improve`](Self::improve) as optimisation pass `pass` of this control period (several
    /// iterations a tick): pass 0 is `improve` itself; a later pass samples other noise, that of
    /// iteration `self.iteration() + (pass << 48)` (wrapping), around the plan the earlier
    /// passes left.
    pub fn improve_pass<E>(
        &mut self,
        engine: &mut E,
        x0: &SVector<T, NX>,
        t0: T,
        pass: u16,
    ) -> Result<UpdateStatus<T>, E::Error>
    where
        E: RolloutEngine<T, NX, NU, N> + ?Sized,
    {
        self.improve_at(
            engine,
            x0,
            t0,
            self.iteration.wrapping_add(u64::from(pass) << 48),
        )
    }

    fn improve_at<E>(
        &mut self,
        engine: &mut E,
        x0: &SVector<T, NX>,
        t0: T,
        iteration: u64,
    ) -> Result<UpdateStatus<T>, E::Error>
    where
        E: RolloutEngine<T, NX, NU, N> + ?Sized,
    {
        let before = self.plan;
        match engine.improve(&self.config, x0, t0, &mut self.plan, iteration) {
            Ok(status) if !status.degenerate && self.plan_is_admissible() => Ok(status),
            Ok(status) => {
                self.plan = before;
                Ok(UpdateStatus::degenerate(status.rollouts, status.non_finite))
            }
            Err(e) => {
                self.plan = before;
                Err(e)
            }
        }
    }

    /// Every entry of the plan finite and inside the bounds.
    fn plan_is_admissible(&self) -> bool {
        let p = self.config.params();
        self.plan.iter().all(|u| {
            u.iter()
                .zip(p.u_min.iter().zip(p.u_max.iter()))
                .all(|(v, (lo, hi))| v.is_finite() && v >= lo && v <= hi)
        })
    }

    /// Starts an offloaded iteration: empties the accumulator and returns the ticket.
    pub fn begin(&mut self) -> Ticket {
        // At the configured temperature: an earlier `temper` applied to its iteration only.
        self.acc = Accumulator::for_config(&self.config);
        self.feed_epoch = self.feed_epoch.wrapping_add(1);
        Ticket {
            seed: self.config.params().seed,
            iteration: self.iteration,
            rollouts: self.config.rollouts(),
        }
    }

    /// Sets this iteration's temperature from all of its total costs (an offload link's
    /// all-costs mode), between [`begin`](Self::begin) and the first feed: under an adaptive
    /// temperature the fit ([`fit_temperature`]), otherwise the configured temperature with
    /// the effective sample size it gives. `None` (and the configured temperature) when no
    /// cost is finite. Refused once a rollout has been fed.
    pub fn temper(&mut self, costs: &[T]) -> Result<Option<TemperatureFit<T>>, FeedError> {
        let fed = self.acc.status().rollouts;
        if fed > 0 {
            return Err(FeedError::TemperAfterFeed { fed });
        }
        let fit = match self.config.ess_target() {
            Some(target) => fit_temperature(costs, target),
            None => {
                let tau = self.config.weight_temperature();
                CostRange::of(costs).map(|range| TemperatureFit {
                    temperature: tau,
                    effective_samples: effective_samples_at(costs.iter().copied(), range.min, tau),
                    steps: 0,
                    converged: true,
                })
            }
        };
        let tau = fit.map_or(self.config.weight_temperature(), |f| f.temperature);
        self.acc = Accumulator::new(self.config.params().weighting, tau);
        Ok(fit)
    }

    fn check(&self, iteration: u64, k: u32) -> Result<(), FeedError> {
        if iteration != self.iteration {
            return Err(FeedError::StaleIteration {
                got: iteration,
                expected: self.iteration,
            });
        }
        let rollouts = self.config.rollouts();
        if k >= rollouts {
            return Err(FeedError::RolloutIndex { index: k, rollouts });
        }
        Ok(())
    }

    /// Feeds rollout `k`'s total cost (weighting [`Weighting::Total`]); its perturbations are
    /// regenerated from the seed. A non-finite cost is counted and gets zero weight.
    pub fn feed_total(&mut self, iteration: u64, k: u32, cost: T) -> Result<(), FeedError> {
        self.feed_total_with(&SeededNoise, iteration, k, cost)
    }

    /// [`feed_total`](Self::feed_total) with the perturbations made from `noise`'s normals (the
    /// same source the rollouts were sampled with).
    pub fn feed_total_with<S>(
        &mut self,
        noise: &S,
        iteration: u64,
        k: u32,
        cost: T,
    ) -> Result<(), FeedError>
    where
        S: NoiseSource<T, NU> + ?Sized,
        S::Error: Into<FeedError>,
    {
        self.check(iteration, k)?;
        if self.config.params().weighting != Weighting::Total {
            return Err(FeedError::WrongWeighting);
        }
        let mut du = perturbations(&self.config, noise, iteration, k)?;
        let plan = &self.plan;
        self.acc
            .add_total(cost, plan.iter().map(|u| du.next_clamped(u)));
        Ok(())
    }

    /// Feeds rollout `k`'s cost-to-go profile (weighting [`Weighting::CostToGo`]).
    pub fn feed_cost_to_go(
        &mut self,
        iteration: u64,
        k: u32,
        cost_to_go: &[T; N],
    ) -> Result<(), FeedError> {
        self.feed_cost_to_go_with(&SeededNoise, iteration, k, cost_to_go)
    }

    /// [`feed_cost_to_go`](Self::feed_cost_to_go) with the perturbations made from `noise`'s
    /// normals.
    pub fn feed_cost_to_go_with<S>(
        &mut self,
        noise: &S,
        iteration: u64,
        k: u32,
        cost_to_go: &[T; N],
    ) -> Result<(), FeedError>
    where
        S: NoiseSource<T, NU> + ?Sized,
        S::Error: Into<FeedError>,
    {
        self.check(iteration, k)?;
        if self.config.params().weighting != Weighting::CostToGo {
            return Err(FeedError::WrongWeighting);
        }
        let mut du = perturbations(&self.config, noise, iteration, k)?;
        let plan = &self.plan;
        self.acc
            .add_cost_to_go(cost_to_go, plan.iter().map(|u| du.next_clamped(u)));
        Ok(())
    }

    /// [`feed_total`](Self::feed_total), refusing an index already fed since the last
    /// [`begin`](Self::begin) ([`FeedError::Duplicate`], counted in `seen`).
    pub fn feed_total_once<const W: usize>(
        &mut self,
        seen: &mut FeedSet<W>,
        iteration: u64,
        k: u32,
        cost: T,
    ) -> Result<(), FeedError> {
        self.check(iteration, k)?;
        if self.config.params().weighting != Weighting::Total {
            return Err(FeedError::WrongWeighting);
        }
        seen.claim(self.feed_epoch, k, self.config.rollouts())?;
        self.feed_total(iteration, k, cost)
    }

    /// [`feed_cost_to_go`](Self::feed_cost_to_go), refusing an index already fed since the last
    /// [`begin`](Self::begin) ([`FeedError::Duplicate`], counted in `seen`).
    pub fn feed_cost_to_go_once<const W: usize>(
        &mut self,
        seen: &mut FeedSet<W>,
        iteration: u64,
        k: u32,
        cost_to_go: &[T; N],
    ) -> Result<(), FeedError> {
        self.check(iteration, k)?;
        if self.config.params().weighting != Weighting::CostToGo {
            return Err(FeedError::WrongWeighting);
        }
        seen.claim(self.feed_epoch, k, self.config.rollouts())?;
        self.feed_cost_to_go(iteration, k, cost_to_go)
    }

    /// The status of the rollouts fed so far, without applying anything.
    pub fn pending_status(&self) -> UpdateStatus<T> {
        self.acc.status()
    }

    /// Applies the update from the rollouts fed since [`begin`](Self::begin). A degenerate
    /// update (nothing finite was fed) leaves the plan unchanged.
    pub fn finish(&mut self) -> UpdateStatus<T> {
        let status = self.acc.apply(&mut self.plan, &self.config);
        self.acc.reset();
        status
    }

    /// Executes `u_0`: returns it, shifts the plan (appending `u_init`) and advances the
    /// iteration counter (Algorithm 1 lines 16-19).
    pub fn advance(&mut self) -> SVector<T, NU> {
        self.iteration = self.iteration.wrapping_add(1);
        self.plan.shift(self.config.params().u_init)
    }
}

/// The perturbation stream of rollout `k` made from `noise`'s normals.
fn perturbations<'a, 's, T, S, const NU: usize>(
    config: &'a Config<T, NU>,
    noise: &'s S,
    iteration: u64,
    k: u32,
) -> Result<PerturbationStream<'a, T, NU, S::Normals<'s>>, FeedError>
where
    T: Real,
    S: NoiseSource<T, NU> + ?Sized,
    S::Error: Into<FeedError>,
{
    let normals = noise
        .normals(config.params().seed, iteration, k)
        .map_err(Into::into)?;
    Ok(PerturbationStream::from_normals(config, normals))
}

/// The rollout indices fed since a controller's last `begin`, in `32 * W` bits the caller sizes
/// for its `K` (no allocation): with it, [`Mppi::feed_total_once`] refuses a duplicate.
#[derive(Clone, Debug)]
pub struct FeedSet<const W: usize> {
    bits: [u32; W],
    epoch: u64,
    duplicates: u32,
}

impl<const W: usize> Default for FeedSet<W> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const W: usize> FeedSet<W> {
    /// The most indices (so the largest `K`) the set can track.
    pub const CAPACITY: usize = 32 * W;

    /// An empty set.
    pub const fn new() -> Self {
        Self {
            bits: [0; W],
            epoch: 0,
            duplicates: 0,
        }
    }

    /// Duplicates refused so far.
    pub fn duplicates(&self) -> u32 {
        self.duplicates
    }

    /// Marks `k` fed in accumulation `epoch`; refuses it if it already was.
    fn claim(&mut self, epoch: u64, k: u32, rollouts: u32) -> Result<(), FeedError> {
        let too_small = FeedError::FeedSetTooSmall {
            rollouts,
            capacity: Self::CAPACITY,
        };
        if rollouts as usize > Self::CAPACITY {
            return Err(too_small);
        }
        if epoch != self.epoch {
            self.bits = [0; W];
            self.epoch = epoch;
        }
        let word = self.bits.get_mut((k / 32) as usize).ok_or(too_small)?;
        let bit = 1u32 << (k % 32);
        if *word & bit != 0 {
            self.duplicates = self.duplicates.saturating_add(1);
            return Err(FeedError::Duplicate { index: k });
        }
        *word |= bit;
        Ok(())
    }
}
