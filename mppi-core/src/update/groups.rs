//! Weights per group of control channels: each vehicle of a team weighed by its own cost.
//!
//! The update of Eq. (34) weighs every channel of rollout `k` by `exp(-S~_k / lambda)`, the
//! cost of the whole system. When the `NU` channels split into `G` groups of `W` (a team's
//! vehicles: group `g` owns channels `g W .. (g + 1) W`) and the cost into shares
//! `S~_k = sum_g S~_{g,k}`, the update per group weighs group `g`'s channels by its own share:
//!
//! ```text
//! u_{i,c} <- u_{i,c} + sum_k w_{g,i,k} du_{i,k,c}   (c in group g),
//! w_{g,i,k} = exp(-S~_{g,i,k} / lambda_g) / sum_k' exp(-S~_{g,i,k'} / lambda_g)
//! ```
//!
//! Where the shares do not couple (each depends only on its group's controls, and the noise is
//! independent across groups), the optimal distribution is the product of each group's own, and
//! this estimates the same update with the variance of one group's costs instead of the sum's.
//! Where they couple (a team's separation penalty, a shared crash) it is an approximation, not
//! the paper's update. Each group has its own temperature, fitted to its own totals under an
//! adaptive temperature: the spread of one vehicle's share is not the team's.
//!
//! The control cost splits into the shares only when `R` (and so `Sigma_u`) is block diagonal
//! over the groups; [`check_groups`] says so before a run.

use nalgebra::SVector;

use super::{Accumulator, UpdateStatus, fit_temperature};
use crate::noise::{NoiseSource, PerturbationStream};
use crate::scalar::fixed;
use crate::{Config, ParamError, Plan, Real, Weighting};

/// Checks that `NU` channels split into `G` groups of `W` and that `config`'s exploration
/// covariance does not couple two groups (entries off the groups' diagonal blocks are `0`).
///
/// # Errors
/// [`ParamError::GroupLayout`] when `G * W != NU` or `G = 0`; [`ParamError::NotBlockDiagonal`]
/// naming `noise_cov` and the first coupling entry.
pub fn check_groups<T: Real, const NU: usize, const W: usize, const G: usize>(
    config: &Config<T, NU>,
) -> Result<(), ParamError> {
    if G == 0 || G.checked_mul(W) != Some(NU) {
        return Err(ParamError::GroupLayout {
            channels: NU,
            groups: G,
            width: W,
        });
    }
    let cov = &config.params().noise_cov;
    for row in 0..NU {
        for col in 0..NU {
            let coupled = row / W != col / W;
            if coupled && cov.get((row, col)).is_some_and(|v| *v != T::zero()) {
                return Err(ParamError::NotBlockDiagonal {
                    field: "noise_cov",
                    row,
                    col,
                });
            }
        }
    }
    Ok(())
}

/// The streaming update with one weighting per group: `G` accumulators over `W` channels each,
/// which together update an `NU = G W` channel plan.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupedAccumulator<T: Real, const W: usize, const N: usize, const G: usize> {
    groups: [Accumulator<T, W, N>; G],
}

impl<T: Real, const W: usize, const N: usize, const G: usize> GroupedAccumulator<T, W, N, G> {
    /// Empty accumulators for `weighting`, group `g` at temperature `temperatures[g]`.
    pub fn new(weighting: Weighting, temperatures: [T; G]) -> Self {
        Self {
            groups: temperatures.map(|t| Accumulator::new(weighting, t)),
        }
    }

    /// Group `g`'s accumulator (`None` when `g >= G`).
    pub fn group(&self, g: usize) -> Option<&Accumulator<T, W, N>> {
        self.groups.get(g)
    }

    /// Adds a rollout: group `g` weighed by its cost-to-go `rows[g]` (`rows[g][0]` its total;
    /// under [`Weighting::Total`] only the total is used), `du` the rollout's (clamped)
    /// perturbations of all `NU` channels.
    pub fn add<const NU: usize>(&mut self, rows: &[[T; N]; G], du: &[SVector<T, NU>; N]) {
        for (g, (acc, row)) in self.groups.iter_mut().zip(rows.iter()).enumerate() {
            let own = du.iter().map(|d| channels::<T, NU, W>(d, g));
            match (acc.weighting(), row.first()) {
                (Weighting::Total, Some(total)) => acc.add_total(*total, own),
                _ => acc.add_cost_to_go(row, own),
            }
        }
    }

    /// Merges another set of rollouts group by group ([`Accumulator::merge`]); `false` (and
    /// nothing merged into that group) where a group's weighting or temperature differs.
    pub fn merge(&mut self, other: &Self) -> bool {
        let mut all = true;
        for (a, b) in self.groups.iter_mut().zip(other.groups.iter()) {
            all &= a.merge(b);
        }
        all
    }

    /// The status of the update: the group with the fewest effective samples (a degenerate
    /// group first; the lowest-numbered on a tie), with `min_cost` the sum of the groups' smallest shares (a lower bound on
    /// the smallest total, not one rollout's) and `mean_cost` the sum of their means (the mean
    /// total, where every share was finite).
    pub fn status(&self) -> UpdateStatus<T> {
        let mut worst: Option<UpdateStatus<T>> = None;
        let (mut min, mut mean) = (T::zero(), T::zero());
        for acc in &self.groups {
            let st = acc.status();
            min += st.min_cost;
            mean += st.mean_cost;
            let replace = worst.is_none_or(|w| {
                !w.degenerate && (st.degenerate || st.effective_samples < w.effective_samples)
            });
            if replace {
                worst = Some(st);
            }
        }
        let mut status = worst.unwrap_or_else(|| UpdateStatus::degenerate(0, 0));
        if !status.degenerate {
            status.min_cost = min;
            status.mean_cost = mean;
        }
        status
    }

    /// Applies each group's update to its own channels of `plan` (clamped into `config`'s
    /// bounds) and returns [`status`](Self::status). A degenerate group leaves its channels
    /// unchanged; the others still move.
    pub fn apply<const NU: usize>(
        &self,
        plan: &mut Plan<T, NU, N>,
        config: &Config<T, NU>,
    ) -> UpdateStatus<T> {
        for (g, acc) in self.groups.iter().enumerate() {
            if acc.status().degenerate {
                continue;
            }
            for (i, u) in plan.iter_mut().enumerate() {
                let Some(du) = acc.mean_perturbation(i) else {
                    continue;
                };
                let mut moved = *u;
                for (c, d) in du.iter().enumerate() {
                    if let Some(v) = moved.get_mut(g * W + c) {
                        *v += *d;
                    }
                }
                let next = config.clamp(&moved);
                if next.iter().all(|v| v.is_finite()) {
                    *u = next;
                }
            }
        }
        self.status()
    }
}

/// Group `g`'s `W` channels of `du`.
#[inline]
fn channels<T: Real, const NU: usize, const W: usize>(
    du: &SVector<T, NU>,
    g: usize,
) -> SVector<T, W> {
    SVector::<T, W>::from_fn(|c, _| du.get(g * W + c).copied().unwrap_or(T::zero()))
}

/// Each group's temperature for one iteration: fitted to the group's totals (`rows[k][g][0]`)
/// when `config` has an adaptive temperature ([`Config::ess_target`]), else
/// [`Config::weight_temperature`]. `scratch` holds the totals of one group at a time (its
/// length bounds how many rollouts the fit sees).
pub fn group_temperatures<T: Real, const NU: usize, const N: usize, const G: usize>(
    config: &Config<T, NU>,
    rows: &[[[T; N]; G]],
    scratch: &mut [T],
) -> [T; G] {
    let fixed = config.weight_temperature();
    let Some(target) = config.ess_target() else {
        return [fixed; G];
    };
    let mut temps = [fixed; G];
    for (g, temp) in temps.iter_mut().enumerate() {
        let totals = rows.iter().filter_map(|r| r.get(g).and_then(|r| r.first()));
        let mut n = 0;
        for (s, total) in scratch.iter_mut().zip(totals) {
            *s = *total;
            n += 1;
        }
        if let Some(fit) = scratch.get(..n).and_then(|s| fit_temperature(s, target)) {
            *temp = fit.temperature;
        }
    }
    temps
}

/// Adds rollouts `first ..` of `iteration` to `acc`, rollout `first + j`'s group `g` cost-to-go
/// `rows[j][g]`, its perturbations around `plan` regenerated from `noise` (the source the
/// rollouts were sampled with), as [`update_from_costs`](crate::engine::update_from_costs)
/// regenerates them. Chunks of one iteration's rollouts accumulated apart and merged in order
/// ([`GroupedAccumulator::merge`]) give the update of one pass, to rounding.
#[allow(clippy::too_many_arguments)]
pub fn accumulate_group_costs<
    T,
    S,
    const NU: usize,
    const W: usize,
    const N: usize,
    const G: usize,
>(
    acc: &mut GroupedAccumulator<T, W, N, G>,
    config: &Config<T, NU>,
    noise: &S,
    plan: &Plan<T, NU, N>,
    iteration: u64,
    first: u32,
    rows: &[[[T; N]; G]],
) -> Result<(), S::Error>
where
    T: Real,
    S: NoiseSource<T, NU> + ?Sized,
{
    let seed = config.params().seed;
    let mut du = [fixed::zeros::<T, NU, 1>(); N];
    let mut k = first;
    for row in rows {
        let normals = noise.normals(seed, iteration, k)?;
        let mut stream = PerturbationStream::from_normals(config, normals);
        for (d, u) in du.iter_mut().zip(plan.iter()) {
            *d = stream.next_clamped(u);
        }
        acc.add(row, &du);
        k = k.wrapping_add(1);
    }
    Ok(())
}

/// The update per group of one iteration from its stored shares (rollout `k`'s group `g`
/// cost-to-go is `rows[k][g]`, group `g` weighed at `temperatures[g]`): the accumulation of
/// [`accumulate_group_costs`], then [`GroupedAccumulator::apply`]. Run [`check_groups`] on
/// `config` first.
pub fn update_from_group_costs<
    T,
    S,
    const NU: usize,
    const W: usize,
    const N: usize,
    const G: usize,
>(
    config: &Config<T, NU>,
    noise: &S,
    plan: &mut Plan<T, NU, N>,
    iteration: u64,
    rows: &[[[T; N]; G]],
    temperatures: [T; G],
) -> Result<UpdateStatus<T>, S::Error>
where
    T: Real,
    S: NoiseSource<T, NU> + ?Sized,
{
    let mut acc = GroupedAccumulator::<T, W, N, G>::new(config.params().weighting, temperatures);
    accumulate_group_costs(&mut acc, config, noise, plan, iteration, 0, rows)?;
    Ok(acc.apply(plan, config))
}

#[cfg(test)]
mod tests;
