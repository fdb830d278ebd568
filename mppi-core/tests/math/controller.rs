//! The reference controller end to end, the split (offloaded) API, and the multi-vehicle
//! formulation (Sec. IV).

use crate::common::*;
use mppi_core::rollout::{RolloutBuffers, simulate};
use mppi_core::team::{agent_block, block_diagonal};
use mppi_core::update::softmin_weights;
use mppi_core::{Cost, Dynamics, Mppi, MppiParams, ReferenceEngine, RolloutEngine, Weighting};
use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;

/// A planar double integrator per vehicle: x = (px, py, vx, vy), u = (ax, ay).
#[derive(Clone, Copy)]
struct Team<const M: usize>;

impl<const M: usize, const NX: usize, const NU: usize> Dynamics<f64, NX, NU> for Team<M> {
    fn drift(&self, x: &SVector<f64, NX>, _t: f64) -> SVector<f64, NX> {
        SVector::from_fn(|r, _| if r % 4 < 2 { x[r + 2] } else { 0.0 })
    }
    fn control_matrix(&self, _x: &SVector<f64, NX>, _t: f64) -> SMatrix<f64, NX, NU> {
        SMatrix::from_fn(|r, c| {
            if r % 4 >= 2 && c == (r / 4) * 2 + (r % 4 - 2) {
                1.0
            } else {
                0.0
            }
        })
    }
}

/// Each vehicle to its goal, plus a coupling penalty when two vehicles come close.
struct TeamCost<const M: usize> {
    goals: [[f64; 2]; M],
}

impl<const M: usize, const NX: usize> Cost<f64, NX> for TeamCost<M> {
    fn running(&self, x: &SVector<f64, NX>, _step: usize) -> f64 {
        let mut c = 0.0;
        for j in 0..M {
            let (px, py) = (x[4 * j], x[4 * j + 1]);
            c += (px - self.goals[j][0]).powi(2) + (py - self.goals[j][1]).powi(2);
            c += 0.1 * (x[4 * j + 2].powi(2) + x[4 * j + 3].powi(2));
            for l in 0..j {
                let d2 = (px - x[4 * l]).powi(2) + (py - x[4 * l + 1]).powi(2);
                c += 10.0 * (-d2 / 0.1).exp();
            }
        }
        c
    }
    fn terminal(&self, x: &SVector<f64, NX>) -> f64 {
        10.0 * Cost::<f64, NX>::running(self, x, 0)
    }
}

fn team_params(k: usize, weighting: Weighting, seed: u64) -> MppiParams<f64, 4> {
    let mut p = MppiParams::<f64, 4>::isotropic(1.0, 2.0, 0.05, k, 0.5);
    p.u_min = SVector::repeat(-2.0);
    p.u_max = SVector::repeat(2.0);
    p.weighting = weighting;
    p.seed = seed;
    p
}

const N: usize = 20;

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..config() })]

    /// The split API (costs fed in any order, noise regenerated from the seed) gives the plan
    /// of the all-in-one reference path: bit for bit in the same order, within 1e-12 otherwise.
    #[test]
    fn split_api_equals_reference_step(seed in any::<u64>(), ctg in any::<bool>(), reverse in any::<bool>()) {
        let weighting = if ctg { Weighting::CostToGo } else { Weighting::Total };
        let params = team_params(32, weighting, seed);
        let x0 = SVector::<f64, 8>::from_column_slice(&[0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]);
        let cost = TeamCost::<2> { goals: [[1.0, 1.0], [0.0, 1.0]] };
        let mut a = Mppi::<f64, 8, 4, N>::new(params).unwrap();
        let mut b = a.clone();
        let mut engine = ReferenceEngine::<_, _, f64, 4, N>::new(Team::<2>, &cost);
        let out = a.step(&mut engine, &x0, 0.0).unwrap();

        let ticket = b.begin();
        let mut buf = RolloutBuffers::<f64, 4, N>::default();
        let order: Vec<u32> = if reverse { (0..32).rev().collect() } else { (0..32).collect() };
        for k in order {
            simulate(&Team::<2>, &cost, b.config(), &x0, 0.0, b.plan(), ticket.iteration, k, &mut buf);
            match weighting {
                Weighting::Total => b.feed_total(ticket.iteration, k, buf.cost_to_go[0]).unwrap(),
                Weighting::CostToGo => b.feed_cost_to_go(ticket.iteration, k, &buf.cost_to_go).unwrap(),
            }
        }
        let status = b.finish();
        let u0 = b.advance();
        prop_assert_eq!(status.rollouts, out.status.rollouts);
        if reverse {
            prop_assert!((u0 - out.control).norm() < 1e-12);
            for (x, y) in a.plan().iter().zip(b.plan().iter()) {
                prop_assert!((x - y).norm() < 1e-12);
            }
        } else {
            prop_assert_eq!(u0, out.control);
            prop_assert_eq!(a.plan(), b.plan());
        }
    }

    /// Eq. (42): each agent's update is its block of the team update, with the team's weights.
    #[test]
    fn per_agent_update_is_the_block_of_the_team_update(seed in any::<u64>()) {
        let params = team_params(48, Weighting::Total, seed);
        let cfg = params.validate(N).unwrap();
        let x0 = SVector::<f64, 8>::from_column_slice(&[0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0]);
        let cost = TeamCost::<2> { goals: [[1.0, 1.0], [-1.0, 1.0]] };
        let mut engine = ReferenceEngine::<_, _, f64, 4, N>::new(Team::<2>, &cost);
        let start = mppi_core::Plan::<f64, 4, N>::filled(SVector::repeat(0.1));
        let mut team_plan = start;
        engine.improve(&cfg, &x0, 0.0, &mut team_plan, 0).unwrap();

        // Per agent: the team's total costs give the weights; each agent averages its own
        // block of the perturbations (Eq. 42).
        let mut costs = vec![0.0; 48];
        let mut dus = vec![];
        let mut buf = RolloutBuffers::<f64, 4, N>::default();
        for (k, c) in costs.iter_mut().enumerate() {
            *c = simulate(&Team::<2>, &cost, &cfg, &x0, 0.0, &start, 0, k as u32, &mut buf);
            dus.push(buf.perturbations);
        }
        let mut w = vec![0.0; 48];
        softmin_weights(&costs, 1.0, &mut w);
        for j in 0..2 {
            for i in 0..N {
                let mut u_j: SVector<f64, 2> = agent_block(&start.steps()[i], j).unwrap();
                for k in 0..48 {
                    let du_j: SVector<f64, 2> = agent_block(&dus[k][i], j).unwrap();
                    u_j += du_j * w[k];
                }
                let team_j: SVector<f64, 2> = agent_block(&team_plan.steps()[i], j).unwrap();
                prop_assert!((u_j - team_j).norm() < 1e-12, "agent {j} step {i}");
            }
        }
    }
}

#[test]
fn team_control_weight_is_block_diagonal() {
    // R~ = BlockDiag(R_1, R_2) (Eq. 35) is what lambda Sigma_u^-1 gives for block noise.
    let s1 = SMatrix::<f64, 2, 2>::new(0.5, 0.1, 0.1, 0.3);
    let s2 = SMatrix::<f64, 2, 2>::identity() * 0.2;
    let cov: SMatrix<f64, 4, 4> = block_diagonal(&[s1, s2]).unwrap();
    let mut p = team_params(8, Weighting::Total, 0);
    p.noise_cov = cov;
    let cfg = p.validate(N).unwrap();
    let r = cfg.control_weight();
    let r1 = s1.try_inverse().unwrap();
    let r2 = s2.try_inverse().unwrap();
    let want: SMatrix<f64, 4, 4> = block_diagonal(&[r1, r2]).unwrap();
    assert!((r - want).norm() < 1e-9);
}

#[test]
fn closed_loop_team_reaches_goals_without_colliding() {
    let params = team_params(256, Weighting::CostToGo, 7);
    let cost = TeamCost::<2> {
        goals: [[1.0, 0.5], [-1.0, 0.5]],
    };
    let mut ctrl = Mppi::<f64, 8, 4, N>::new(params).unwrap();
    let mut engine = ReferenceEngine::<_, _, f64, 4, N>::new(Team::<2>, &cost);
    let mut x = SVector::<f64, 8>::from_column_slice(&[-0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0]);
    for it in 0..100 {
        let out = ctrl.step(&mut engine, &x, it as f64 * 0.05).unwrap();
        assert!(!out.status.degenerate);
        x = Dynamics::<f64, 8, 4>::step(&Team::<2>, &x, &out.control, 0.0, 0.05);
    }
    for (j, g) in cost.goals.iter().enumerate() {
        let d = ((x[4 * j] - g[0]).powi(2) + (x[4 * j + 1] - g[1]).powi(2)).sqrt();
        assert!(d < 0.15, "vehicle {j} ended {d} from its goal");
    }
}

/// A model that blows up: every rollout's cost is NaN, so the update is degenerate and the
/// plan is kept (only shifted).
struct Explode;
impl Dynamics<f64, 1, 1> for Explode {
    fn drift(&self, _x: &SVector<f64, 1>, _t: f64) -> SVector<f64, 1> {
        SVector::<f64, 1>::new(f64::NAN)
    }
    fn control_matrix(&self, _x: &SVector<f64, 1>, _t: f64) -> SMatrix<f64, 1, 1> {
        SMatrix::<f64, 1, 1>::new(1.0)
    }
}
struct Quadratic;
impl Cost<f64, 1> for Quadratic {
    fn running(&self, x: &SVector<f64, 1>, _step: usize) -> f64 {
        x[0] * x[0]
    }
}

#[test]
fn degenerate_update_keeps_the_plan_and_says_so() {
    let mut p = MppiParams::<f64, 1>::isotropic(1.0, 1.0, 0.1, 16, 1.0);
    p.u_init = SVector::<f64, 1>::new(0.0);
    let mut ctrl = Mppi::<f64, 1, 1, 4>::new(p).unwrap();
    ctrl.set_plan(mppi_core::Plan::from_steps(
        [0.1, 0.2, 0.3, 0.4].map(SVector::<f64, 1>::new),
    ));
    let mut engine = ReferenceEngine::<_, _, f64, 1, 4>::new(Explode, Quadratic);
    let out = ctrl
        .step(&mut engine, &SVector::<f64, 1>::new(0.0), 0.0)
        .unwrap();
    assert!(out.status.degenerate);
    assert_eq!(out.status.non_finite, 16);
    assert_eq!(out.control[0], 0.1);
    let kept: Vec<f64> = ctrl.plan().iter().map(|u| u[0]).collect();
    assert_eq!(kept, vec![0.2, 0.3, 0.4, 0.0]);
}

#[test]
fn stale_and_out_of_range_feeds_are_refused() {
    let mut p = MppiParams::<f64, 1>::isotropic(1.0, 1.0, 0.1, 4, 1.0);
    p.weighting = Weighting::Total;
    let mut ctrl = Mppi::<f64, 1, 1, 4>::new(p).unwrap();
    let t = ctrl.begin();
    assert!(ctrl.feed_total(t.iteration + 1, 0, 1.0).is_err());
    assert!(ctrl.feed_total(t.iteration, 4, 1.0).is_err());
    assert!(ctrl.feed_cost_to_go(t.iteration, 0, &[1.0; 4]).is_err());
    assert!(ctrl.feed_total(t.iteration, 3, 1.0).is_ok());
    assert_eq!(ctrl.pending_status().rollouts, 1);
}
