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
mod tests {
    use super::*;
    use crate::engine::{StoredCosts, update_from_costs};
    use crate::update::{EssTarget, Temperature, effective_samples_at};
    use crate::{MppiParams, SeededNoise};
    use std::string::ToString;
    use std::vec;
    use std::vec::Vec;

    const K: usize = 7;
    const N: usize = 3;

    fn cfg(weighting: Weighting) -> Config<f64, 4> {
        let mut p = MppiParams::<f64, 4>::isotropic(0.5, 2.0, 0.1, K, 1.5);
        p.weighting = weighting;
        p.u_min = SVector::repeat(-2.0);
        p.u_max = SVector::repeat(2.0);
        p.validate(N).unwrap()
    }

    /// Rollout `k`'s cost-to-go for group `g`: a decreasing profile that differs by group.
    fn share(k: usize, g: usize) -> [f64; N] {
        let base = ((k * 7 + g * 3) % 5) as f64 * 0.9 + 0.3 * g as f64;
        [base + 1.0, base * 0.6 + 0.5, base * 0.2]
    }

    fn rows(k: usize) -> Vec<[[f64; N]; 2]> {
        (0..k).map(|k| [share(k, 0), share(k, 1)]).collect()
    }

    fn start() -> Plan<f64, 4, N> {
        Plan::filled(SVector::<f64, 4>::new(0.1, -0.2, 0.3, 0.0))
    }

    fn grouped(
        config: &Config<f64, 4>,
        rows: &[[[f64; N]; 2]],
        temps: [f64; 2],
    ) -> Plan<f64, 4, N> {
        let mut plan = start();
        update_from_group_costs::<_, _, 4, 2, N, 2>(
            config,
            &SeededNoise,
            &mut plan,
            3,
            rows,
            temps,
        )
        .unwrap();
        plan
    }

    #[test]
    fn one_group_is_the_joint_update() {
        for weighting in [Weighting::CostToGo, Weighting::Total] {
            let c = cfg(weighting);
            let joint_rows: Vec<[f64; N]> = (0..K).map(|k| share(k, 0)).collect();
            let mut joint = start();
            let costs = match weighting {
                Weighting::Total => {
                    let totals: Vec<f64> = joint_rows.iter().map(|r| r[0]).collect();
                    update_from_costs(
                        &c,
                        &SeededNoise,
                        &mut joint,
                        3,
                        StoredCosts::Totals(&totals),
                        0.7,
                    )
                    .unwrap()
                }
                Weighting::CostToGo => update_from_costs(
                    &c,
                    &SeededNoise,
                    &mut joint,
                    3,
                    StoredCosts::CostToGo(&joint_rows),
                    0.7,
                )
                .unwrap(),
            };
            let one: Vec<[[f64; N]; 1]> = joint_rows.iter().map(|r| [*r]).collect();
            let mut plan = start();
            let st = update_from_group_costs::<_, _, 4, 4, N, 1>(
                &c,
                &SeededNoise,
                &mut plan,
                3,
                &one,
                [0.7],
            )
            .unwrap();
            assert_eq!(plan, joint, "{weighting:?}");
            assert_eq!(st, costs, "{weighting:?}");
        }
    }

    #[test]
    fn groups_with_the_joint_costs_give_the_joint_update() {
        let c = cfg(Weighting::CostToGo);
        let totals: Vec<[f64; N]> = (0..K).map(|k| share(k, 0)).collect();
        let mut joint = start();
        update_from_costs(
            &c,
            &SeededNoise,
            &mut joint,
            3,
            StoredCosts::CostToGo(&totals),
            0.7,
        )
        .unwrap();
        let same: Vec<[[f64; N]; 2]> = totals.iter().map(|r| [*r, *r]).collect();
        assert_eq!(grouped(&c, &same, [0.7, 0.7]), joint);
    }

    #[test]
    fn a_groups_channels_depend_only_on_its_own_costs() {
        let c = cfg(Weighting::CostToGo);
        let base = rows(K);
        let mut other = base.clone();
        for r in &mut other {
            r[1] = [r[1][0] * 3.0 + 1.0, r[1][1] * 0.5, 0.0];
        }
        let (a, b) = (
            grouped(&c, &base, [0.7, 0.4]),
            grouped(&c, &other, [0.7, 0.4]),
        );
        let mut moved = false;
        for (ua, ub) in a.iter().zip(b.iter()) {
            assert_eq!((ua[0], ua[1]), (ub[0], ub[1]));
            moved |= ua[2] != ub[2] || ua[3] != ub[3];
        }
        assert!(moved, "group 1's channels must follow its costs");
        // Group 1's temperature moves only group 1.
        let hot = grouped(&c, &base, [0.7, 40.0]);
        for (ua, uh) in a.iter().zip(hot.iter()) {
            assert_eq!((ua[0], ua[1]), (uh[0], uh[1]));
        }
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn matches_a_direct_softmin_per_group_and_step() {
        let c = cfg(Weighting::CostToGo);
        let r = rows(K);
        let temps = [0.7, 0.4];
        let plan = grouped(&c, &r, temps);
        // The perturbations the update regenerates, computed here from the seeded streams.
        let current = start();
        let du: Vec<Vec<SVector<f64, 4>>> = (0..K)
            .map(|k| {
                let n = NoiseSource::<f64, 4>::normals(&SeededNoise, c.params().seed, 3, k as u32)
                    .unwrap();
                let mut s = PerturbationStream::from_normals(&c, n);
                current.iter().map(|u| s.next_clamped(u)).collect()
            })
            .collect();
        for i in 0..N {
            for (g, tau) in temps.iter().enumerate() {
                let costs: Vec<f64> = r.iter().map(|row| row[g][i]).collect();
                let min = costs.iter().copied().fold(f64::INFINITY, f64::min);
                let e: Vec<f64> = costs.iter().map(|s| (-(s - min) / tau).exp()).collect();
                let sum: f64 = e.iter().sum();
                for ch in 2 * g..2 * g + 2 {
                    let mean: f64 = (0..K).map(|k| e[k] / sum * du[k][i][ch]).sum();
                    let want = (current.steps()[i][ch] + mean).clamp(-2.0, 2.0);
                    assert!(
                        (plan.steps()[i][ch] - want).abs() <= 1e-12,
                        "step {i} channel {ch}: {} against {want}",
                        plan.steps()[i][ch]
                    );
                }
            }
        }
    }

    #[test]
    fn merged_halves_equal_one_pass() {
        let c = cfg(Weighting::CostToGo);
        let r = rows(K);
        let du = |k: usize| [SVector::<f64, 4>::repeat(k as f64 * 0.1 - 0.3); N];
        let mut one = GroupedAccumulator::<f64, 2, N, 2>::new(Weighting::CostToGo, [0.7, 0.4]);
        let mut a = one.clone();
        let mut b = one.clone();
        for (k, row) in r.iter().enumerate() {
            one.add(row, &du(k));
            if k < 3 {
                a.add(row, &du(k))
            } else {
                b.add(row, &du(k))
            }
        }
        assert!(a.merge(&b));
        let (mut p1, mut p2) = (start(), start());
        one.apply(&mut p1, &c);
        a.apply(&mut p2, &c);
        for (x, y) in p1.iter().zip(p2.iter()) {
            assert!((x - y).abs().max() <= 1e-12);
        }
        let other = GroupedAccumulator::<f64, 2, N, 2>::new(Weighting::CostToGo, [0.7, 0.5]);
        assert!(!a.merge(&other), "a group's temperature differs");
    }

    #[test]
    fn the_status_sums_the_shares_and_reports_the_fewest_samples() {
        let r = rows(K);
        // Group 1 at a tenth of group 0's temperature: far fewer effective samples.
        let mut acc = GroupedAccumulator::<f64, 2, N, 2>::new(Weighting::CostToGo, [0.7, 0.07]);
        for row in &r {
            acc.add(row, &[SVector::<f64, 4>::zeros(); N]);
        }
        let (g0, g1) = (
            acc.group(0).unwrap().status(),
            acc.group(1).unwrap().status(),
        );
        assert!(g1.effective_samples < g0.effective_samples);
        let st = acc.status();
        assert_eq!(st.min_cost, g0.min_cost + g1.min_cost);
        let mean = r.iter().map(|x| x[0][0] + x[1][0]).sum::<f64>() / K as f64;
        assert!((st.mean_cost - mean).abs() < 1e-12);
        assert_eq!(
            (st.effective_samples, st.temperature),
            (g1.effective_samples, 0.07)
        );
        assert!(acc.group(2).is_none());
        // A tie (group 1's costs and temperature twice group 0's: the same weights, bit for bit)
        // reports the lower-numbered group.
        let mut tie = GroupedAccumulator::<f64, 2, N, 2>::new(Weighting::CostToGo, [0.7, 1.4]);
        for row in &r {
            tie.add(
                &[row[0], row[0].map(|c| 2.0 * c)],
                &[SVector::<f64, 4>::zeros(); N],
            );
        }
        let st = tie.status();
        assert_eq!(
            st.effective_samples,
            tie.group(1).unwrap().status().effective_samples
        );
        assert_eq!(st.temperature, 0.7);
    }

    #[test]
    fn a_degenerate_group_keeps_its_channels_and_is_reported() {
        let c = cfg(Weighting::CostToGo);
        let mut r = rows(K);
        for row in &mut r {
            row[0] = [f64::NAN; N];
        }
        let plan = grouped(&c, &r, [0.7, 0.4]);
        let mut st_plan = start();
        let st = update_from_group_costs::<_, _, 4, 2, N, 2>(
            &c,
            &SeededNoise,
            &mut st_plan,
            3,
            &r,
            [0.7, 0.4],
        )
        .unwrap();
        assert!(st.degenerate);
        assert_eq!(st.non_finite, K as u32);
        let mut moved = false;
        for (u, s) in plan.iter().zip(start().iter()) {
            assert_eq!((u[0], u[1]), (s[0], s[1]));
            moved |= u[2] != s[2];
        }
        assert!(moved, "the finite group still updates");
    }

    #[test]
    fn each_group_gets_the_temperature_of_its_own_target() {
        let mut p = MppiParams::<f64, 4>::isotropic(0.5, 2.0, 0.1, 400, 1.5);
        p.temperature = Temperature::Adaptive(EssTarget::Count(20.0));
        let c = p.validate(N).unwrap();
        // Group 1's shares spread ten times wider: its temperature must be about ten times.
        let r: Vec<[[f64; N]; 2]> = (0..400)
            .map(|k| {
                let s = (k as f64 * 0.37).sin() * 5.0 + 6.0;
                [[s; N], [10.0 * s; N]]
            })
            .collect();
        let mut scratch = vec![0.0; 400];
        let temps = group_temperatures(&c, &r, &mut scratch);
        for (g, t) in temps.iter().enumerate() {
            let totals = r.iter().map(|x| x[g][0]);
            let min = r.iter().map(|x| x[g][0]).fold(f64::INFINITY, f64::min);
            let ess = effective_samples_at(totals, min, *t);
            assert!((ess - 20.0).abs() <= 1e-3 * 20.0, "group {g}: ess {ess}");
        }
        assert!((temps[1] / temps[0] - 10.0).abs() < 1e-3);
        // Without an adaptive temperature both groups get the configured one.
        let fixed = cfg(Weighting::CostToGo);
        assert_eq!(group_temperatures(&fixed, &r, &mut scratch), [0.5, 0.5]);
    }

    #[test]
    fn the_layout_and_a_coupling_covariance_are_refused_by_name() {
        let c = cfg(Weighting::CostToGo);
        assert_eq!(check_groups::<f64, 4, 2, 2>(&c), Ok(()));
        assert_eq!(
            check_groups::<f64, 4, 3, 2>(&c),
            Err(ParamError::GroupLayout {
                channels: 4,
                groups: 2,
                width: 3
            })
        );
        assert!(check_groups::<f64, 4, 4, 0>(&c).is_err());
        let mut p = *c.params();
        p.noise_cov[(1, 2)] = 0.1;
        p.noise_cov[(2, 1)] = 0.1;
        let coupled = p.validate(N).unwrap();
        assert_eq!(
            check_groups::<f64, 4, 2, 2>(&coupled),
            Err(ParamError::NotBlockDiagonal {
                field: "noise_cov",
                row: 1,
                col: 2
            })
        );
        // Within a block the covariance may be full.
        p.noise_cov[(1, 2)] = 0.0;
        p.noise_cov[(2, 1)] = 0.0;
        p.noise_cov[(0, 1)] = 0.5;
        p.noise_cov[(1, 0)] = 0.5;
        assert_eq!(
            check_groups::<f64, 4, 2, 2>(&p.validate(N).unwrap()),
            Ok(())
        );
        let msg = ParamError::NotBlockDiagonal {
            field: "noise_cov",
            row: 1,
            col: 2,
        }
        .to_string();
        assert!(msg.contains("noise_cov[1][2]"), "{msg}");
    }
}
