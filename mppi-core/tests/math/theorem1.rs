//! Theorem 1 (Eq. 29-31) against a direct evaluation of the two Gaussian log-densities, and the
//! special case of Sec. III.C against the general form.

use crate::common::*;
use mppi_core::likelihood::{control_terms, exploration_coeff};
use mppi_core::theorem1::{
    ImportanceTerms, general_update, path_integral_sigma, substitution_matrix,
};
use mppi_core::update::Accumulator;
use mppi_core::{Plan, Weighting};
use nalgebra::{SMatrix, SVector};
use proptest::prelude::*;

/// The absolute tolerance of a log ratio. `Sigma >= 0.2 I`, `A = L U` with unit `L` and
/// `|diag U| >= 0.5`, `|z|, |mu| <= 3`: the log ratios stay below about 1e5 in size, so f64
/// rounding stays below 1e-9.
const LOG_RATIO_TOL: f64 = 1e-7;
/// The absolute tolerance of the special-case terms: `dt / lambda <= 20`, `|u|, |du| <= 2`,
/// `R <= 4 + 0.3`: terms below about 1e5.
const SPECIAL_TOL: f64 = 1e-7;

fn to_mat<const N: usize>(v: &[f64]) -> SMatrix<f64, N, N> {
    SMatrix::<f64, N, N>::from_row_slice(v)
}

/// `log N(z; 0, Sigma/dt) - log N(z; mu, Lambda/dt)` with `Lambda = A Sigma A^T`, computed with
/// the plain-Rust reference (no nalgebra).
fn direct_log_ratio(sigma: &[f64], a: &[f64], z: &[f64], mu: &[f64], dt: f64, n: usize) -> f64 {
    let lambda = matmul(&matmul(a, sigma, n), &transpose(a, n), n);
    let p: Vec<f64> = sigma.iter().map(|v| v / dt).collect();
    let q: Vec<f64> = lambda.iter().map(|v| v / dt).collect();
    log_normal(z, &vec![0.0; n], &p, n) - log_normal(z, mu, &q, n)
}

macro_rules! theorem1_for_dim {
    ($name:ident, $n:literal) => {
        proptest! {
            #![proptest_config(config())]
            #[test]
            fn $name(
                m in square($n), am in square($n), ad in vector($n, 1.5),
                z in vector($n, 3.0), mu in vector($n, 3.0), dt in 0.005f64..0.2,
                lambda in 1e-3f64..10.0,
            ) {
                let sigma = spd_from(&m, $n, 0.2);
                let a = invertible_from(&am, &ad, $n);
                let terms = ImportanceTerms::new(&to_mat::<$n>(&sigma), &to_mat::<$n>(&a)).unwrap();
                let zv = SVector::<f64, $n>::from_column_slice(&z);
                let muv = SVector::<f64, $n>::from_column_slice(&mu);
                let got = terms.log_ratio(&zv, &muv, dt);
                let want = direct_log_ratio(&sigma, &a, &z, &mu, dt, $n);
                prop_assert!((got - want).abs() <= LOG_RATIO_TOL, "dim {}: {got} vs {want}", $n);
                // The pieces: log|det A| by elimination, and the cost a rollout is charged,
                // lambda (dt/2) Q = -lambda (log p/q - log|det A|).
                let log_det = crate::reference::log_abs_det(&a, $n);
                prop_assert!((terms.log_det_a() - log_det).abs() <= 1e-12, "dim {}: log det", $n);
                let charged = terms.running_cost(&zv, &muv, dt, lambda);
                prop_assert!((charged + lambda * (want - log_det)).abs() <= lambda * LOG_RATIO_TOL,
                    "dim {}: running cost {charged} vs {}", $n, -lambda * (want - log_det));
            }
        }
    };
}

theorem1_for_dim!(theorem1_dim1, 1);
theorem1_for_dim!(theorem1_dim2, 2);
theorem1_for_dim!(theorem1_dim3, 3);
theorem1_for_dim!(theorem1_dim4, 4);
theorem1_for_dim!(theorem1_dim5, 5);
theorem1_for_dim!(theorem1_dim6, 6);

macro_rules! special_case_for_dim {
    ($name:ident, $n:literal) => {
        proptest! {
            #![proptest_config(config())]
            /// With A = sqrt(nu) I, Sigma = lambda G_c R^-1 G_c^T, z - mu = G_c du, mu = G_c u:
            /// (dt/2) Q_i = (dt/lambda) [ (1-1/nu)/2 du^T R du + u^T R du + 1/2 u^T R u ].
            #[test]
            fn $name(
                gm in square($n), gd in vector($n, 1.5), rm in square($n),
                u in vector($n, 2.0), du in vector($n, 2.0),
                lambda in 1e-2f64..10.0, nu in 0.2f64..2000.0, dt in 0.005f64..0.2,
            ) {
                let g = to_mat::<$n>(&invertible_from(&gm, &gd, $n));
                let r = to_mat::<$n>(&spd_from(&rm, $n, 0.3));
                let r_inv = r.try_inverse().unwrap();
                let sigma = path_integral_sigma(lambda, &g, &r_inv);
                let a = SMatrix::<f64, $n, $n>::identity() * nu.sqrt();
                let terms = ImportanceTerms::new(&sigma, &a).unwrap();
                let uv = SVector::<f64, $n>::from_column_slice(&u);
                let duv = SVector::<f64, $n>::from_column_slice(&du);
                let mu = g * uv;
                let z = mu + g * duv;
                let general = dt / 2.0 * terms.q(&z, &mu);
                let special = dt / lambda * control_terms(&uv, &duv, &r, exploration_coeff(nu));
                // The special case written out by the reference: (1 - 1/nu)/2 du^T R du
                // + u^T R du + 1/2 u^T R u, with dt/lambda.
                let rm = crate::common::spd_from(&rm, $n, 0.3);
                let (r_du, r_u) = (crate::reference::mat_vec(&rm, &du, $n), crate::reference::mat_vec(&rm, &u, $n));
                let want = dt / lambda * ((1.0 - 1.0 / nu) / 2.0 * crate::reference::dot(&du, &r_du)
                    + crate::reference::dot(&u, &r_du) + 0.5 * crate::reference::dot(&u, &r_u));
                prop_assert!((special - want).abs() <= SPECIAL_TOL, "dim {}: special {special} reference {want}", $n);
                prop_assert!((general - want).abs() <= SPECIAL_TOL,
                    "dim {}: general {general} reference {want}", $n);
            }
        }
    };
}

special_case_for_dim!(special_case_dim1, 1);
special_case_for_dim!(special_case_dim2, 2);
special_case_for_dim!(special_case_dim3, 3);
special_case_for_dim!(special_case_dim4, 4);

const K: usize = 24;
const N: usize = 5;
const NU: usize = 2;

proptest! {
    #![proptest_config(config())]
    /// A full update: state costs and perturbations drawn once; the special-case costs with the
    /// update of Eq. (34) equal the Theorem 1 costs with the general update of Eq. (32).
    #[test]
    fn general_sampler_update_equals_special_case_update(
        gm in square(NU), gd in vector(NU, 1.5), rm in square(NU),
        plan in prop::collection::vec(vector(NU, 1.0), N),
        dus in prop::collection::vec(prop::collection::vec(vector(NU, 1.0), N), K),
        state_costs in prop::collection::vec(vector(N, 5.0), K),
        lambda in 0.05f64..5.0, nu in 1.0f64..50.0, dt in 0.01f64..0.1,
        cost_to_go in any::<bool>(),
    ) {
        let g = to_mat::<NU>(&invertible_from(&gm, &gd, NU));
        let r = to_mat::<NU>(&spd_from(&rm, NU, 0.3));
        let r_inv = r.try_inverse().unwrap();
        let sigma = path_integral_sigma(lambda, &g, &r_inv);
        let terms = ImportanceTerms::new(&sigma, &(SMatrix::<f64, NU, NU>::identity() * nu.sqrt())).unwrap();
        let gcal = substitution_matrix(&g, &r_inv).unwrap();
        let weighting = if cost_to_go { Weighting::CostToGo } else { Weighting::Total };
        let mut special = Accumulator::<f64, NU, N>::new(weighting, lambda);
        // The general update averages the innovation z - mu = G_c du.
        let mut general = Accumulator::<f64, NU, N>::new(weighting, lambda);
        let u: Vec<SVector<f64, NU>> = plan.iter().map(|v| SVector::from_column_slice(v)).collect();
        let coeff = exploration_coeff(nu);
        let mut special_costs = Vec::with_capacity(K);
        for k in 0..K {
            let du: Vec<SVector<f64, NU>> = dus[k].iter().map(|v| SVector::from_column_slice(v)).collect();
            let mut cs = [0.0; N];
            let mut cg = [0.0; N];
            for i in 0..N {
                cs[i] = dt * (state_costs[k][i] + control_terms(&u[i], &du[i], &r, coeff));
                let mu = g * u[i];
                cg[i] = dt * state_costs[k][i] + terms.running_cost(&(mu + g * du[i]), &mu, dt, lambda);
            }
            for i in (0..N - 1).rev() {
                cs[i] += cs[i + 1];
                cg[i] += cg[i + 1];
            }
            special_costs.push(cs);
            let innov: Vec<SVector<f64, NU>> = du.iter().map(|d| g * d).collect();
            match weighting {
                Weighting::Total => {
                    special.add_total(cs[0], du.iter().copied());
                    general.add_total(cg[0], innov.iter().copied());
                }
                Weighting::CostToGo => {
                    special.add_cost_to_go(&cs, du.iter().copied());
                    general.add_cost_to_go(&cg, innov.iter().copied());
                }
            }
        }
        for i in 0..N {
            let want = u[i] + special.mean_perturbation(i).unwrap();
            let got = general_update(&gcal, &g, &u[i], &general.mean_perturbation(i).unwrap());
            prop_assert!((want - got).norm() <= 1e-7 * (1.0 + want.norm()), "step {i}: {want} vs {got}");
        }
        // And through the plan API.
        let mut p = Plan::<f64, NU, N>::from_steps(core::array::from_fn(|i| u[i]));
        let cfg = {
            let mut params = mppi_core::MppiParams::<f64, NU>::isotropic(lambda, nu, dt, K, 1.0);
            params.weighting = weighting;
            params.validate(N).unwrap()
        };
        special.apply(&mut p, &cfg);
        let totals: Vec<f64> = special_costs.iter().map(|c| c[0]).collect();
        for i in 0..N {
            let at_i: Vec<f64> = special_costs.iter().map(|c| c[i]).collect();
            let w = softmin_ref(if cost_to_go { &at_i } else { &totals }, lambda);
            let want: SVector<f64, NU> = u[i] + (0..K).map(|k| SVector::<f64, NU>::from_column_slice(&dus[k][i]) * w[k]).sum::<SVector<f64, NU>>();
            prop_assert!((p.steps()[i] - want).norm() <= 1e-9, "plan step {i}: {} vs {want}", p.steps()[i]);
        }
    }
}

/// A double integrator `x = (p, v)`: only `v` is directly actuated (`ACTUATED_START = 1`), with
/// a state-dependent gain so that `G_c` is not constant.
struct Actuated;

impl mppi_core::Dynamics<f64, 2, 1> for Actuated {
    const ACTUATED_START: usize = 1;
    fn drift(&self, x: &SVector<f64, 2>, _t: f64) -> SVector<f64, 2> {
        SVector::<f64, 2>::new(x[1], -0.5 * x[1] + 0.2 * x[0])
    }
    fn control_matrix(&self, x: &SVector<f64, 2>, _t: f64) -> SMatrix<f64, 2, 1> {
        SMatrix::<f64, 2, 1>::new(0.0, 1.0 + 0.5 * x[0] * x[0])
    }
}

proptest! {
    #![proptest_config(config())]

    /// Prop. 1: `z = (x^c_next - x^c)/dt - f_c(x)` and `mu = G_c(x) u` on the actuated block,
    /// by the reference's own arithmetic; for an Euler step `z - mu = G_c du`.
    #[test]
    fn innovation_is_the_actuated_block_of_the_step(
        x in prop::array::uniform2(-2.0f64..2.0), u in -1.0f64..1.0, du in -3.0f64..3.0,
        dt in 0.005f64..0.2,
    ) {
        use mppi_core::Dynamics;
        let xv = SVector::<f64, 2>::from(x);
        let next = Actuated.step(&xv, &SVector::<f64, 1>::new(u + du), 0.0, dt);
        let (z, mu) = mppi_core::theorem1::innovation::<f64, _, 2, 1, 1>(
            &Actuated, &xv, &next, &SVector::<f64, 1>::new(u), 0.0, dt).unwrap();
        let g = 1.0 + 0.5 * x[0] * x[0];
        let f_c = -0.5 * x[1] + 0.2 * x[0];
        prop_assert!((z[0] - ((next[1] - x[1]) / dt - f_c)).abs() <= 1e-9);
        prop_assert!((mu[0] - g * u).abs() <= 1e-12);
        prop_assert!((z[0] - mu[0] - g * du).abs() <= 1e-6);
    }
}

#[test]
fn innovation_refuses_a_partition_that_does_not_match() {
    use mppi_core::LikelihoodError;
    use mppi_core::theorem1::innovation;
    let (x, u) = (SVector::<f64, 2>::zeros(), SVector::<f64, 1>::zeros());
    // NC = 2 asks for x^c = x[0..2], but the model's actuated block starts at 1.
    assert_eq!(
        innovation::<f64, _, 2, 1, 2>(&Actuated, &x, &x, &u, 0.0, 0.1),
        Err(LikelihoodError::PartitionMismatch {
            actuated_start: 1,
            expected: 0
        })
    );
    // NC larger than NX: refused even when the start (saturated at 0) matches.
    struct Full;
    impl mppi_core::Dynamics<f64, 2, 1> for Full {
        fn drift(&self, _x: &SVector<f64, 2>, _t: f64) -> SVector<f64, 2> {
            SVector::zeros()
        }
        fn control_matrix(&self, _x: &SVector<f64, 2>, _t: f64) -> SMatrix<f64, 2, 1> {
            SMatrix::<f64, 2, 1>::new(1.0, 1.0)
        }
    }
    assert_eq!(
        innovation::<f64, _, 2, 1, 3>(&Full, &x, &x, &u, 0.0, 0.1),
        Err(LikelihoodError::PartitionMismatch {
            actuated_start: 0,
            expected: 0
        })
    );
    assert!(innovation::<f64, _, 2, 1, 1>(&Actuated, &x, &x, &u, 0.0, 0.1).is_ok());
}

/// Three states, the last two directly actuated by two controls through a full `G_c`.
struct TwoActuated;

impl mppi_core::Dynamics<f64, 3, 2> for TwoActuated {
    const ACTUATED_START: usize = 1;
    fn drift(&self, x: &SVector<f64, 3>, _t: f64) -> SVector<f64, 3> {
        SVector::<f64, 3>::new(x[1] + x[2], -0.3 * x[0], 0.7 * x[1] - x[2])
    }
    fn control_matrix(&self, x: &SVector<f64, 3>, _t: f64) -> SMatrix<f64, 3, 2> {
        SMatrix::<f64, 3, 2>::new(0.0, 0.0, 1.0, 0.5 * x[0], -0.2, 2.0)
    }
}

proptest! {
    #![proptest_config(config())]

    /// Prop. 1 on a two-state actuated block that starts after the first state: each entry of
    /// `z` and `mu` comes from its own row.
    #[test]
    fn innovation_reads_each_row_of_the_actuated_block(
        x in prop::array::uniform3(-2.0f64..2.0), u in prop::array::uniform2(-1.0f64..1.0),
        next in prop::array::uniform3(-2.0f64..2.0), dt in 0.005f64..0.2,
    ) {
        use mppi_core::Dynamics;
        let (xv, nv) = (SVector::<f64, 3>::from(x), SVector::<f64, 3>::from(next));
        let (z, mu) = mppi_core::theorem1::innovation::<f64, _, 3, 2, 2>(
            &TwoActuated, &xv, &nv, &SVector::<f64, 2>::from(u), 0.0, dt).unwrap();
        let f = TwoActuated.drift(&xv, 0.0);
        let g = TwoActuated.control_matrix(&xv, 0.0);
        for r in 0..2 {
            let row = 1 + r;
            prop_assert!((z[r] - ((next[row] - x[row]) / dt - f[row])).abs() <= 1e-9, "z[{r}]");
            prop_assert!((mu[r] - (g[(row, 0)] * u[0] + g[(row, 1)] * u[1])).abs() <= 1e-12, "mu[{r}]");
        }
    }
}

#[test]
fn innovation_takes_the_whole_state_when_every_state_is_actuated() {
    use mppi_core::theorem1::innovation;
    struct Full;
    impl mppi_core::Dynamics<f64, 2, 2> for Full {
        fn drift(&self, x: &SVector<f64, 2>, _t: f64) -> SVector<f64, 2> {
            -x
        }
        fn control_matrix(&self, _x: &SVector<f64, 2>, _t: f64) -> SMatrix<f64, 2, 2> {
            SMatrix::<f64, 2, 2>::new(1.0, 0.5, 0.0, 2.0)
        }
    }
    let x = SVector::<f64, 2>::new(1.0, -1.0);
    let next = SVector::<f64, 2>::new(1.5, 0.0);
    let (z, mu) = innovation::<f64, _, 2, 2, 2>(
        &Full,
        &x,
        &next,
        &SVector::<f64, 2>::new(1.0, 1.0),
        0.0,
        0.5,
    )
    .unwrap();
    assert_eq!((z[0], z[1]), (2.0, 1.0));
    assert_eq!((mu[0], mu[1]), (1.5, 2.0));
}
