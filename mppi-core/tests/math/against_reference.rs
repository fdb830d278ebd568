//! The core against the plain-f64 reference (`reference.rs`), on the same standard normals: the
//! rollout cost (noise from the Cholesky factor, exploration term, cross term, control cost, dt),
//! the weights (sign and temperature), the cost-to-go, the update of both weightings, the shift,
//! the controller over several steps, the split API and the team update (Eq. 42).
//!
//! Tolerances are fixed in advance. The inputs are bounded (states within a few units, costs
//! below about 1e3, `lambda >= 0.05`), so within one iteration f64 rounding stays below 1e-11
//! (the largest of 1e5 drawn cases: 8e-12 on the plan); the absolute tolerances leave two orders
//! of margin. Over several control steps the rounding grows: a plan's rounding moves the state,
//! and the softmin weights answer a change of cost `dS` with a relative change `dS / lambda`. In
//! 1e5 drawn cases the third step's plan differs from the reference by up to 8e-10 (relative to
//! `1 + |u|`: 8e-11), with a heavier tail than one step; the multi-step test therefore compares
//! relative to `1 + |u|` with `STEPS_TOL`, still five orders below what a wrong formula moves.

use mppi_core::noise::NoiseTensor;
use mppi_core::rollout::{RolloutBuffers, simulate, simulate_with};
use mppi_core::{
    Cost, Dynamics, Mppi, MppiParams, Plan, ReferenceEngine, RolloutEngine, Weighting,
};
use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;

use crate::common::config;
use crate::reference::{self as re, Model, Problem, Unicycle};

/// Costs and cost-to-go.
const COST_TOL: f64 = 1e-8;
/// Perturbations and plans.
const PLAN_TOL: f64 = 1e-9;
/// Plans, controls and states after several control steps, relative to `1 + |reference|`.
const STEPS_TOL: f64 = 1e-8;

const N: usize = 6;
const NU: usize = 2;
const NX: usize = 3;

impl Dynamics<f64, NX, NU> for Unicycle {
    fn drift(&self, x: &SVector<f64, NX>, t: f64) -> SVector<f64, NX> {
        SVector::from_column_slice(&re::Model::f(self, x.as_slice(), t))
    }
    fn control_matrix(&self, x: &SVector<f64, NX>, t: f64) -> SMatrix<f64, NX, NU> {
        SMatrix::from_row_slice(&re::Model::g(self, x.as_slice(), t))
    }
}

impl Cost<f64, NX> for Unicycle {
    fn running(&self, x: &SVector<f64, NX>, step: usize) -> f64 {
        re::Model::q(self, x.as_slice(), step)
    }
    fn terminal(&self, x: &SVector<f64, NX>) -> f64 {
        re::Model::phi(self, x.as_slice())
    }
    fn terminated(&self, x: &SVector<f64, NX>) -> bool {
        self.crashed(x.as_slice(), None)
    }
}

/// A drawn problem: parameters, model, start, plan and one tensor of normals.
#[derive(Clone, Debug)]
pub struct Case {
    pub params: MppiParams<f64, NU>,
    pub model: Unicycle,
    pub x0: [f64; NX],
    pub plan: Vec<Vec<f64>>,
    /// `K x N x NU` standard normals, flat.
    pub eps: Vec<f64>,
}

impl Case {
    pub fn problem(&self) -> Problem {
        let p = &self.params;
        Problem {
            nu: NU,
            lambda: p.lambda,
            explore: p.nu,
            dt: p.dt,
            sigma: (0..NU * NU)
                .map(|i| p.noise_cov[(i / NU, i % NU)])
                .collect(),
            u_min: p.u_min.iter().copied().collect(),
            u_max: p.u_max.iter().copied().collect(),
            u_init: p.u_init.iter().copied().collect(),
            total: p.weighting == Weighting::Total,
        }
    }
    pub fn core_plan(&self) -> Plan<f64, NU, N> {
        Plan::from_steps(core::array::from_fn(|i| {
            SVector::from_column_slice(&self.plan[i])
        }))
    }
    pub fn eps_row(&self, k: usize) -> Vec<Vec<f64>> {
        (0..N)
            .map(|i| self.eps[(k * N + i) * NU..(k * N + i + 1) * NU].to_vec())
            .collect()
    }
    pub fn rollouts(&self) -> usize {
        self.params.rollouts
    }
    /// The reference rollouts of this case around `plan` from `x0`.
    pub fn reference_rollouts(&self, x0: &[f64], plan: &[Vec<f64>]) -> Vec<re::Rollout> {
        let p = self.problem();
        (0..self.rollouts())
            .map(|k| {
                let du = re::perturbations(&p, plan, &self.eps_row(k));
                re::rollout(&p, &self.model, x0, 0.0, plan, &du)
            })
            .collect()
    }
}

prop_compose! {
    /// Non-diagonal `Sigma_u`, both weightings, bounds that bind on one channel or none.
    pub fn case()(
        k in 2usize..12,
        lambda in 0.05f64..5.0, explore in 0.5f64..50.0, dt in 0.01f64..0.1,
        s00 in 0.05f64..1.0, s11 in 0.05f64..1.0, rho in -0.8f64..0.8,
        bound in prop::option::of(0.2f64..2.0),
        total in any::<bool>(),
        floor in 0.2f64..5.0,
        x0 in prop::array::uniform3(-1.0f64..1.0),
        plan in prop::collection::vec(prop::collection::vec(-0.5f64..0.5, NU), N),
    )(
        eps in prop::collection::vec(-3.0f64..3.0, k * N * NU),
        k in Just(k), lambda in Just(lambda), explore in Just(explore), dt in Just(dt),
        s00 in Just(s00), s11 in Just(s11), rho in Just(rho), bound in Just(bound),
        total in Just(total), floor in Just(floor), x0 in Just(x0), plan in Just(plan),
    ) -> Case {
        let s01 = rho * (s00 * s11).sqrt();
        let mut params = MppiParams::<f64, NU>::isotropic(lambda, explore, dt, k, 1.0);
        params.noise_cov = SMatrix::<f64, NU, NU>::new(s00, s01, s01, s11);
        if let Some(b) = bound {
            params.u_min[1] = -b;
            params.u_max[1] = b;
        }
        params.weighting = if total { Weighting::Total } else { Weighting::CostToGo };
        let plan = plan
            .into_iter()
            .map(|u| vec![u[0], u[1].clamp(params.u_min[1], params.u_max[1])])
            .collect();
        Case { params, model: Unicycle { floor }, x0, plan, eps }
    }
}

fn close(a: &[f64], b: &[f64], tol: f64) -> Result<(), TestCaseError> {
    prop_assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        prop_assert!((x - y).abs() <= tol, "{:?} vs {:?}", a, b);
    }
    Ok(())
}

/// `|a - b| <= tol (1 + |b|)` entrywise: the plans after several steps reach tens of units.
fn close_rel(a: &[f64], b: &[f64], tol: f64) -> Result<(), TestCaseError> {
    prop_assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        prop_assert!((x - y).abs() <= tol * (1.0 + y.abs()), "{:?} vs {:?}", a, b);
    }
    Ok(())
}

fn plan_vec(plan: &Plan<f64, NU, N>) -> Vec<f64> {
    plan.iter().flat_map(|u| u.iter().copied()).collect()
}

fn flat(plan: &[Vec<f64>]) -> Vec<f64> {
    plan.iter().flatten().copied().collect()
}

proptest! {
    #![proptest_config(config())]

    /// Each rollout's perturbations and cost-to-go, from the same normals.
    #[test]
    fn rollout_costs_match_the_reference(c in case()) {
        let cfg = c.params.validate(N).unwrap();
        let tensor = NoiseTensor::<f64, NU, N>::new(&c.eps).unwrap();
        let x0 = SVector::from(c.x0);
        let mut buf = RolloutBuffers::<f64, NU, N>::default();
        let want = c.reference_rollouts(&c.x0, &c.plan);
        for (k, w) in want.iter().enumerate() {
            let total = simulate_with(&c.model, &c.model, &cfg, &tensor, &x0, 0.0, &c.core_plan(), 3, k as u32, &mut buf).unwrap();
            close(&buf.perturbations.iter().flat_map(|d| d.iter().copied()).collect::<Vec<_>>(), &flat(&w.du), PLAN_TOL)?;
            close(&buf.cost_to_go, &w.cost_to_go, COST_TOL)?;
            prop_assert!((total - w.cost_to_go[0]).abs() <= COST_TOL);
        }
    }

    /// The seeded streams: the reference regenerates the normals from the written contract.
    #[test]
    fn seeded_rollouts_match_the_reference(c in case(), seed in any::<u64>(), iteration in any::<u64>()) {
        let mut params = c.params;
        params.seed = seed;
        let cfg = params.validate(N).unwrap();
        let p = c.problem();
        let mut buf = RolloutBuffers::<f64, NU, N>::default();
        for k in 0..c.rollouts() as u32 {
            let normals = re::seeded::normals(seed, iteration, k, N * NU);
            let eps: Vec<Vec<f64>> = normals.chunks(NU).map(<[f64]>::to_vec).collect();
            let du = re::perturbations(&p, &c.plan, &eps);
            let want = re::rollout(&p, &c.model, &c.x0, 0.0, &c.plan, &du);
            simulate(&c.model, &c.model, &cfg, &SVector::from(c.x0), 0.0, &c.core_plan(), iteration, k, &mut buf);
            close(&buf.perturbations.iter().flat_map(|d| d.iter().copied()).collect::<Vec<_>>(), &flat(&want.du), PLAN_TOL)?;
            close(&buf.cost_to_go, &want.cost_to_go, COST_TOL)?;
        }
    }

    /// One iteration of the reference engine: the updated plan and the status (minimum cost and
    /// effective sample size of the total-cost weights).
    #[test]
    fn engine_update_matches_the_reference(c in case()) {
        let cfg = c.params.validate(N).unwrap();
        let tensor = NoiseTensor::<f64, NU, N>::new(&c.eps).unwrap();
        let mut engine = ReferenceEngine::<_, _, f64, NU, N, _>::with_noise(c.model, c.model, tensor);
        let mut plan = c.core_plan();
        let status = engine.improve(&cfg, &SVector::from(c.x0), 0.0, &mut plan, 0).unwrap();
        let rollouts = c.reference_rollouts(&c.x0, &c.plan);
        let want = re::update(&c.problem(), &c.plan, &rollouts);
        close(&plan_vec(&plan), &flat(&want), PLAN_TOL)?;
        let totals: Vec<f64> = rollouts.iter().map(|r| r.cost_to_go[0]).collect();
        let min = totals.iter().copied().fold(f64::INFINITY, f64::min);
        prop_assert!((status.min_cost - min).abs() <= COST_TOL);
        let ess = re::effective_samples(&re::weights(&totals, c.params.lambda));
        prop_assert!((status.effective_samples - ess).abs() <= 1e-9 * c.rollouts() as f64);
        prop_assert_eq!(status.rollouts as usize, c.rollouts());
        prop_assert!(!status.degenerate);
    }

    /// The controller over three control steps on a plant: each executed control, the shift
    /// with `u_init`, and the iteration counter (the same tensor every iteration).
    #[test]
    fn controller_steps_match_the_reference(c in case(), init in -0.3f64..0.3) {
        let mut params = c.params;
        params.u_init = SVector::from([init, init.clamp(params.u_min[1], params.u_max[1])]);
        let tensor = NoiseTensor::<f64, NU, N>::new(&c.eps).unwrap();
        let mut mppi = Mppi::<f64, NX, NU, N>::new(params).unwrap();
        mppi.set_plan(c.core_plan());
        let mut engine = ReferenceEngine::<_, _, f64, NU, N, _>::with_noise(c.model, c.model, tensor);
        let p = Problem { u_init: params.u_init.iter().copied().collect(), ..c.problem() };
        let (mut x, mut plan) = (c.x0.to_vec(), c.plan.clone());
        let mut xs = SVector::from(c.x0);
        for step in 0..3u64 {
            prop_assert_eq!(mppi.iteration(), step);
            let out = mppi.step(&mut engine, &xs, 0.0).unwrap();
            let updated = re::update(&p, &plan, &c.reference_rollouts(&x, &plan));
            let (u0, shifted) = re::shift(&updated, &p.u_init);
            close_rel(out.control.as_slice(), &u0, STEPS_TOL)?;
            close_rel(&plan_vec(mppi.plan()), &flat(&shifted), STEPS_TOL)?;
            x = re::euler(&c.model, &x, &u0, 0.0, p.dt);
            xs = c.model.step(&xs, &out.control, 0.0, p.dt);
            close_rel(xs.as_slice(), &x, STEPS_TOL)?;
            plan = shifted;
        }
        prop_assert_eq!(mppi.iteration(), 3);
    }

    /// The split API: costs fed back in reverse order, perturbations regenerated from the same
    /// tensor, give the reference plan.
    #[test]
    fn split_feeds_match_the_reference(c in case()) {
        let tensor = NoiseTensor::<f64, NU, N>::new(&c.eps).unwrap();
        let mut mppi = Mppi::<f64, NX, NU, N>::new(c.params).unwrap();
        mppi.set_plan(c.core_plan());
        let ticket = mppi.begin();
        let rollouts = c.reference_rollouts(&c.x0, &c.plan);
        for (k, r) in rollouts.iter().enumerate().rev() {
            let cost_to_go: [f64; N] = core::array::from_fn(|i| r.cost_to_go[i]);
            match c.params.weighting {
                Weighting::Total => mppi.feed_total_with(&tensor, ticket.iteration, k as u32, cost_to_go[0]).unwrap(),
                Weighting::CostToGo => mppi.feed_cost_to_go_with(&tensor, ticket.iteration, k as u32, &cost_to_go).unwrap(),
            }
        }
        let status = mppi.finish();
        prop_assert!(!status.degenerate);
        close(&plan_vec(mppi.plan()), &flat(&re::update(&c.problem(), &c.plan, &rollouts)), PLAN_TOL)?;
        // A rollout the tensor does not hold is refused.
        mppi.begin();
        let beyond = c.rollouts() as u32;
        let mut wider = c.params;
        wider.rollouts = c.rollouts() + 1;
        let mut m2 = Mppi::<f64, NX, NU, N>::new(wider).unwrap();
        let t2 = m2.begin();
        let refused = match c.params.weighting {
            Weighting::Total => m2.feed_total_with(&tensor, t2.iteration, beyond, 1.0),
            Weighting::CostToGo => m2.feed_cost_to_go_with(&tensor, t2.iteration, beyond, &[1.0; N]),
        };
        prop_assert!(matches!(refused, Err(mppi_core::FeedError::Noise(_))));
    }
}

/// Two agents, each a planar integrator `p' = u` (2 states, 2 controls), coupled through the
/// cost; `Sigma_u` block diagonal with a non-diagonal block per agent.
#[derive(Clone, Copy, Debug)]
struct Pair;

impl Model for Pair {
    fn nx(&self) -> usize {
        4
    }
    fn f(&self, _x: &[f64], _t: f64) -> Vec<f64> {
        vec![0.0; 4]
    }
    fn g(&self, _x: &[f64], _t: f64) -> Vec<f64> {
        (0..16)
            .map(|i| if i / 4 == i % 4 { 1.0 } else { 0.0 })
            .collect()
    }
    fn q(&self, x: &[f64], _step: usize) -> f64 {
        let d2 = (x[0] - x[2]).powi(2) + (x[1] - x[3]).powi(2);
        (x[0] - 1.0).powi(2)
            + x[1].powi(2)
            + (x[2] + 1.0).powi(2)
            + x[3].powi(2)
            + 3.0 * (-d2 / 0.2).exp()
    }
    fn phi(&self, _x: &[f64]) -> f64 {
        0.0
    }
    fn crashed(&self, _x: &[f64], _step: Option<usize>) -> bool {
        false
    }
}

impl Dynamics<f64, 4, 4> for Pair {
    fn drift(&self, _x: &SVector<f64, 4>, _t: f64) -> SVector<f64, 4> {
        SVector::zeros()
    }
    fn control_matrix(&self, _x: &SVector<f64, 4>, _t: f64) -> SMatrix<f64, 4, 4> {
        SMatrix::identity()
    }
}

impl Cost<f64, 4> for Pair {
    fn running(&self, x: &SVector<f64, 4>, step: usize) -> f64 {
        Model::q(self, x.as_slice(), step)
    }
}

proptest! {
    #![proptest_config(config())]

    /// Eq. (42): each agent's new plan is its own perturbations averaged with the team's
    /// weights, computed agent by agent by the reference.
    #[test]
    fn team_update_is_per_agent_with_the_team_weights(
        seed in any::<u64>(), rho in prop::array::uniform2(-0.7f64..0.7), total in any::<bool>(),
        eps in prop::collection::vec(-3.0f64..3.0, 8 * N * 4),
    ) {
        let blocks = rho.map(|r| SMatrix::<f64, 2, 2>::new(0.3, 0.3 * r, 0.3 * r, 0.3));
        let sigma: SMatrix<f64, 4, 4> = mppi_core::team::block_diagonal(&blocks).unwrap();
        let mut params = MppiParams::<f64, 4>::isotropic(0.5, 4.0, 0.05, 8, 1.0);
        params.noise_cov = sigma;
        params.seed = seed;
        params.weighting = if total { Weighting::Total } else { Weighting::CostToGo };
        let cfg = params.validate(N).unwrap();
        let tensor = NoiseTensor::<f64, 4, N>::new(&eps).unwrap();
        let mut engine = ReferenceEngine::<_, _, f64, 4, N, _>::with_noise(Pair, Pair, tensor);
        let start = vec![vec![0.1, -0.1, 0.2, 0.0]; N];
        let mut plan = Plan::<f64, 4, N>::from_steps(core::array::from_fn(|i| SVector::from_column_slice(&start[i])));
        engine.improve(&cfg, &SVector::zeros(), 0.0, &mut plan, 0).unwrap();

        let p = Problem {
            nu: 4, lambda: 0.5, explore: 4.0, dt: 0.05,
            sigma: (0..16).map(|i| sigma[(i / 4, i % 4)]).collect(),
            u_min: vec![f64::NEG_INFINITY; 4], u_max: vec![f64::INFINITY; 4], u_init: vec![0.0; 4],
            total,
        };
        let rollouts: Vec<re::Rollout> = (0..8).map(|k| {
            let row: Vec<Vec<f64>> = (0..N).map(|i| eps[(k * N + i) * 4..(k * N + i + 1) * 4].to_vec()).collect();
            let du = re::perturbations(&p, &start, &row);
            re::rollout(&p, &Pair, &[0.0; 4], 0.0, &start, &du)
        }).collect();
        for agent in 0..2 {
            for i in 0..N {
                let costs: Vec<f64> = rollouts.iter().map(|r| if total { r.cost_to_go[0] } else { r.cost_to_go[i] }).collect();
                let w = re::weights(&costs, 0.5);
                for j in 0..2 {
                    let ch = 2 * agent + j;
                    let want = start[i][ch] + rollouts.iter().zip(&w).map(|(r, w)| w * r.du[i][ch]).sum::<f64>();
                    prop_assert!((plan.steps()[i][ch] - want).abs() <= PLAN_TOL, "agent {agent} step {i} channel {j}");
                }
            }
        }
    }
}
