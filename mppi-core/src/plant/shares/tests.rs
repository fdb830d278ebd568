//! Tests of the parent module.
use super::*;
use crate::engine::StoredCosts;
use crate::engine::update_from_costs;
use crate::plant::{
    ModelScalar, NoEnvironment, Of, Plant, PlantCost, PlantParams, team_state_index,
};
use crate::rollout::{RolloutBuffers, simulate};
use crate::update::{EssTarget, Temperature};
use crate::{MppiParams, Weighting};
use std::vec;
use std::vec::Vec;

crate::parameters! {
    /// The toy team's constants.
    pub struct DuoParams / DuoParamsOf {
        /// Drag on each vehicle's velocity [1/s].
        pub drag = 0.4,
        /// The separation penalty's weight.
        pub separation = 3.0,
        /// A vehicle ends the rollout beyond this `x` [m].
        pub wall = 0.23,
    }
}

/// Two vehicles of four states (position, then an `x` velocity), two controls each (an
/// `x` and a `z` push), coupled through a separation penalty charged to vehicle 0.
#[derive(Default)]
struct Duo(DuoParams);

const NX: usize = 8;
const NU: usize = 4;
const N: usize = 6;

impl PlantParams for Duo {
    type Params = DuoParams;
    type Env = NoEnvironment;
    const NAME: &'static str = "duo";
    fn params(&self) -> &DuoParams {
        &self.0
    }
    fn env(&self) -> &NoEnvironment {
        &NoEnvironment
    }
}

fn pos<S: ModelScalar>(x: &[S; NX], j: usize) -> [S; 3] {
    let v = vehicle_state::<Duo, S, NX, NU, 4, 2>(x, j);
    [v[0], v[1], v[2]]
}

impl PlantCost<NX> for Duo {
    const CAN_TERMINATE: bool = true;
    fn running<S: ModelScalar>(p: &Of<Self, S>, e: &NoEnvironment, x: &[S; NX], i: S) -> S {
        let team = [pos(x, 0), pos(x, 1)];
        let mut sum = S::constant(0.0);
        for j in 0..2 {
            let v = vehicle_state::<Self, S, NX, NU, 4, 2>(x, j);
            sum = sum + Self::vehicle_running(p, e, S::constant(j as f64), &v, &team, i);
        }
        sum
    }
    fn terminal<S: ModelScalar>(p: &Of<Self, S>, e: &NoEnvironment, x: &[S; NX]) -> S {
        let a = vehicle_state::<Self, S, NX, NU, 4, 2>(x, 0);
        let b = vehicle_state::<Self, S, NX, NU, 4, 2>(x, 1);
        Self::vehicle_terminal(p, e, S::constant(0.0), &a)
            + Self::vehicle_terminal(p, e, S::constant(1.0), &b)
    }
    fn terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        _: &NoEnvironment,
        x: &[S; NX],
        _: S,
    ) -> S::Mask {
        pos(x, 0)[0].gt(p.wall) | pos(x, 1)[0].gt(p.wall)
    }
}

impl Plant<NX, NU> for Duo {
    const ACTUATED_START: usize = 6;
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; NX], u: &[S; NU], t: S) -> [S; NX] {
        let mut dx = [S::constant(0.0); NX];
        for j in 0..2 {
            let v = vehicle_state::<Self, S, NX, NU, 4, 2>(x, j);
            let f = Self::vehicle_field(p, &v, &[u[2 * j], u[2 * j + 1]], t);
            for (s, fs) in f.into_iter().enumerate() {
                dx[team_state_index(2, 4, 3, j, s)] = fs;
            }
        }
        dx
    }
}

impl TeamPlant<NX, NU, 4, 2> for Duo {
    const VEHICLES: usize = 2;
    const LEADING: usize = 3;
    fn vehicle_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 4], u: &[S; 2], t: S) -> [S; 4] {
        [
            x[3],
            S::constant(0.1) * u[0],
            u[1] * t,
            u[0] - p.drag * x[3],
        ]
    }
    fn vehicle_running<S: ModelScalar>(
        p: &Of<Self, S>,
        _: &NoEnvironment,
        j: S,
        x: &[S; 4],
        team: &[[S; 3]],
        step: S,
    ) -> S {
        let own = x[0] * x[0] + S::constant(2.0) * x[2] * x[2] + x[3] * x[3] * step;
        // Vehicle 0 carries the pair's separation penalty.
        let (a, b) = (team[0], team[1]);
        let d2 = (a[0] - b[0]) * (a[0] - b[0]) + (a[2] - b[2]) * (a[2] - b[2]);
        let sep = p.separation / (S::constant(0.1) + d2);
        own + S::select(j.lt(S::constant(0.5)), sep, S::constant(0.0))
    }
    fn vehicle_terminal<S: ModelScalar>(_: &Of<Self, S>, _: &NoEnvironment, j: S, x: &[S; 4]) -> S {
        (j + S::constant(1.0)) * x[1] * x[1]
    }
}

fn start() -> SVector<f64, NX> {
    // Vehicle 0 at (0, 0.5, 1), vehicle 1 at (0.2, -0.5, 1.2), both at rest.
    SVector::from([0.0, 0.5, 1.0, 0.2, -0.5, 1.2, 0.0, 0.0])
}

fn config(rate: f64, corr: f64, rollouts: usize) -> Config<f64, NU> {
    let mut p = MppiParams::<f64, NU>::isotropic(0.8, 3.0, 0.05, rollouts, 1.5);
    // A full covariance within each vehicle, none across.
    p.noise_cov[(0, 1)] = 0.6;
    p.noise_cov[(1, 0)] = 0.6;
    p.noise_cov[(2, 3)] = -0.4;
    p.noise_cov[(3, 2)] = -0.4;
    p.u_min = SVector::repeat(-4.0);
    p.u_max = SVector::repeat(4.0);
    p.control_rate_weight = rate;
    p.noise_correlation = corr;
    p.validate(N).unwrap()
}

fn plan() -> Plan<f64, NU, N> {
    Plan::filled(SVector::from([0.5, -0.3, 0.2, 0.1]))
}

fn shares(c: &Config<f64, NU>, k: u32) -> ([[f64; N]; 2], [SVector<f64, NU>; N], f64) {
    let model = PlantModel(Duo::default());
    let mut rows = [[0.0; N]; 2];
    let mut du = [SVector::zeros(); N];
    let total = simulate_shares::<Duo, f64, _, NX, NU, 4, 2, 2, N>(
        &model,
        c,
        &SeededNoise,
        &start(),
        0.3,
        &plan(),
        5,
        k,
        &mut du,
        &mut rows,
    )
    .unwrap();
    (rows, du, total)
}

#[test]
fn the_shares_sum_to_the_team_cost_to_go_with_the_rate_and_colour_terms() {
    let model = PlantModel(Duo::default());
    let mut crashed = 0;
    for (rate, corr) in [(0.0, 0.0), (0.02, 0.0), (0.0, 0.6), (0.02, 0.6)] {
        let c = config(rate, corr, 16);
        for k in 0..16 {
            let (rows, du, total) = shares(&c, k);
            let mut buf = RolloutBuffers::<f64, NU, N>::default();
            let joint = simulate(&model, &model, &c, &start(), 0.3, &plan(), 5, k, &mut buf);
            assert_eq!(du, buf.perturbations, "the same rollout");
            for i in 0..N {
                let sum = rows[0][i] + rows[1][i];
                let want = buf.cost_to_go[i];
                assert!(
                    (sum - want).abs() <= 1e-12 * want.abs().max(1.0),
                    "rate {rate}, corr {corr}, k {k}, step {i}: {sum} against {want}"
                );
            }
            assert!((total - joint).abs() <= 1e-12 * joint.abs().max(1.0));
            // Vehicle 0 alone pays the separation: its share differs from vehicle 1's.
            assert_ne!(rows[0][0], rows[1][0]);
            // Whether this rollout hit the wall (and so froze its state).
            let (mut x, mut t) = (start(), 0.3);
            crashed += usize::from((0..N).any(|i| {
                x = model.step(&x, &(plan().steps()[i] + du[i]), t, 0.05);
                t += 0.05;
                model.terminated_at(&x, i)
            }));
        }
    }
    assert!(
        crashed > 0,
        "some rollouts must hit the wall (the frozen state)"
    );
}

#[test]
fn one_vehicles_share_is_the_direct_sum_of_its_terms() {
    // An independent computation of vehicle 1's share: its running cost on the joint
    // rollout's states, its block of R, the rate and correlation terms over its channels.
    let c = config(0.02, 0.6, 4);
    let model = PlantModel(Duo::default());
    let p = DuoParams::default().lift(|_, v| v);
    let (rows, du, _) = shares(&c, 3);
    let r = c.control_weight();
    let (dt, a) = (0.05, 0.6);
    let (mut x, mut t, mut stopped) = (start(), 0.3, false);
    let mut costs = [0.0; N];
    for i in 0..N {
        let u = plan().steps()[i];
        if !stopped {
            x = model.step(&x, &(u + du[i]), t, dt);
            stopped = model.terminated_at(&x, i);
        }
        t += dt;
        let xa: [f64; NX] = x.data.0[0];
        let v = vehicle_state::<Duo, f64, NX, NU, 4, 2>(&xa, 1);
        let team = [pos(&xa, 0), pos(&xa, 1)];
        let q = Duo::vehicle_running(&p, &NoEnvironment, 1.0, &v, &team, i as f64);
        let quad = |x: [f64; 2], y: [f64; 2]| {
            let mut s = 0.0;
            for (aa, xa) in x.iter().enumerate() {
                for (bb, yb) in y.iter().enumerate() {
                    s += xa * r[(2 + aa, 2 + bb)] * yb;
                }
            }
            s
        };
        let (uu, dd) = ([u[2], u[3]], [du[i][2], du[i][3]]);
        let coeff = (1.0 - 1.0 / 3.0) / 2.0;
        let mut cost = dt * (q + coeff * quad(dd, dd) + quad(uu, dd) + 0.5 * quad(uu, uu));
        if i >= 1 {
            let (pu, pd) = (plan().steps()[i - 1], du[i - 1]);
            let dv = [uu[0] + dd[0] - pu[2] - pd[2], uu[1] + dd[1] - pu[3] - pd[3]];
            cost += 0.02 / dt * (dv[0] * dv[0] + dv[1] * dv[1]);
            let e = [dd[0] - a * pd[2], dd[1] - a * pd[3]];
            // m_i = e^T R e / (1 - a^2): the innovation's precision under the OU process.
            cost += dt * (quad(dd, dd) - quad(e, e) / (1.0 - a * a)) / (2.0 * 3.0);
        }
        costs[i] = cost;
    }
    let xa: [f64; NX] = x.data.0[0];
    let mut s = 2.0 * xa[4] * xa[4];
    for i in (0..N).rev() {
        s += costs[i];
        assert!(
            (rows[1][i] - s).abs() <= 1e-12 * s.abs().max(1.0),
            "step {i}: {} against {s}",
            rows[1][i]
        );
    }
}

#[test]
fn the_update_weighs_each_vehicle_by_its_sampled_shares() {
    let c = config(0.0, 0.0, 12);
    let model = PlantModel(Duo::default());
    let mut rows = vec![[[0.0; N]; 2]; 12];
    let mut scratch = vec![0.0; 12];
    let mut per_vehicle = plan();
    improve_groups::<Duo, f64, NX, NU, 4, 2, 2, N>(
        &model,
        &c,
        &start(),
        0.3,
        &mut per_vehicle,
        5,
        &mut rows,
        &mut scratch,
    )
    .unwrap();
    // With the shares replaced by the team's cost-to-go for both vehicles, the update is
    // the joint one.
    let joint_rows: Vec<[f64; N]> = (0..12)
        .map(|k| {
            let mut buf = RolloutBuffers::<f64, NU, N>::default();
            simulate(&model, &model, &c, &start(), 0.3, &plan(), 5, k, &mut buf);
            buf.cost_to_go
        })
        .collect();
    let mut joint = plan();
    update_from_costs(
        &c,
        &SeededNoise,
        &mut joint,
        5,
        StoredCosts::CostToGo(&joint_rows),
        c.weight_temperature(),
    )
    .unwrap();
    let same: Vec<[[f64; N]; 2]> = joint_rows.iter().map(|r| [*r, *r]).collect();
    let mut from_same = plan();
    update_from_group_costs::<f64, _, NU, 2, N, 2>(
        &c,
        &SeededNoise,
        &mut from_same,
        5,
        &same,
        [c.weight_temperature(); 2],
    )
    .unwrap();
    assert_eq!(from_same, joint);
    // And the shares' update is that of `update_from_group_costs` on the sampled shares.
    let sampled: Vec<[[f64; N]; 2]> = (0..12).map(|k| shares(&c, k).0).collect();
    assert_eq!(rows, sampled);
    let mut direct = plan();
    update_from_group_costs::<f64, _, NU, 2, N, 2>(
        &c,
        &SeededNoise,
        &mut direct,
        5,
        &sampled,
        [c.weight_temperature(); 2],
    )
    .unwrap();
    assert_eq!(per_vehicle, direct);
    assert_ne!(
        per_vehicle, joint,
        "the shares weigh differently from the team"
    );
}

#[test]
fn an_adaptive_temperature_is_fitted_per_vehicle() {
    let mut p = *config(0.0, 0.0, 40).params();
    p.temperature = Temperature::Adaptive(EssTarget::Count(6.0));
    p.weighting = Weighting::Total;
    let c = p.validate(N).unwrap();
    let model = PlantModel(Duo::default());
    let mut rows = vec![[[0.0; N]; 2]; 40];
    let mut scratch = vec![0.0; 40];
    let mut moved = plan();
    let st = improve_groups::<Duo, f64, NX, NU, 4, 2, 2, N>(
        &model,
        &c,
        &start(),
        0.3,
        &mut moved,
        5,
        &mut rows,
        &mut scratch,
    )
    .unwrap();
    // The reported group is the one with the fewest samples: both sit at the target.
    assert!((st.effective_samples - 6.0).abs() < 6e-3, "{st:?}");
    let temps = group_temperatures(&c, &rows, &mut scratch);
    assert_ne!(temps[0], temps[1]);
    assert!(st.temperature == temps[0] || st.temperature == temps[1]);
    assert_ne!(moved, plan());
}

#[test]
fn short_buffers_and_a_wrong_layout_are_refused_by_name() {
    let model = PlantModel(Duo::default());
    let c = config(0.0, 0.0, 12);
    let mut plan_ = plan();
    let mut rows = vec![[[0.0; N]; 2]; 11];
    let err = improve_groups::<Duo, f64, NX, NU, 4, 2, 2, N>(
        &model,
        &c,
        &start(),
        0.3,
        &mut plan_,
        5,
        &mut rows,
        &mut [],
    )
    .unwrap_err();
    assert_eq!(
        err,
        ParamError::CountOutOfRange {
            field: "rollouts",
            value: 12,
            min: 1,
            max: 11
        }
    );
    // A fixed temperature reads no scratch; an adaptive one needs K entries of it.
    let mut rows = vec![[[0.0; N]; 2]; 12];
    assert!(
        improve_groups::<Duo, f64, NX, NU, 4, 2, 2, N>(
            &model,
            &c,
            &start(),
            0.3,
            &mut plan_,
            5,
            &mut rows,
            &mut [],
        )
        .is_ok()
    );
    let mut p = *c.params();
    p.temperature = Temperature::Adaptive(EssTarget::Count(3.0));
    let adaptive = p.validate(N).unwrap();
    let err = improve_groups::<Duo, f64, NX, NU, 4, 2, 2, N>(
        &model,
        &adaptive,
        &start(),
        0.3,
        &mut plan_,
        5,
        &mut rows,
        &mut [0.0; 5],
    )
    .unwrap_err();
    assert!(
        matches!(err, ParamError::CountOutOfRange { max: 5, .. }),
        "{err:?}"
    );
    // Vehicles coupled by the covariance.
    p = *c.params();
    p.noise_cov[(1, 2)] = 0.1;
    p.noise_cov[(2, 1)] = 0.1;
    let coupled = p.validate(N).unwrap();
    let err = improve_groups::<Duo, f64, NX, NU, 4, 2, 2, N>(
        &model,
        &coupled,
        &start(),
        0.3,
        &mut plan_,
        5,
        &mut rows,
        &mut [],
    )
    .unwrap_err();
    assert!(matches!(
        err,
        ParamError::NotBlockDiagonal { row: 1, col: 2, .. }
    ));
}
