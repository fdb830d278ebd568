//! Tests of the parent module.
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

fn grouped(config: &Config<f64, 4>, rows: &[[[f64; N]; 2]], temps: [f64; 2]) -> Plan<f64, 4, N> {
    let mut plan = start();
    update_from_group_costs::<_, _, 4, 2, N, 2>(config, &SeededNoise, &mut plan, 3, rows, temps)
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
            let n =
                NoiseSource::<f64, 4>::normals(&SeededNoise, c.params().seed, 3, k as u32).unwrap();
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
