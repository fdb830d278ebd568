//! The core against reference vectors written by numpy (`tests/reference/make_vectors.py`):
//! Theorem 1 with general `A` and `Sigma`, and one full iteration of both weightings on a fixed
//! tensor of normals. Tolerances are absolute, fixed in advance.

use std::collections::HashMap;

use mppi_core::noise::NoiseTensor;
use mppi_core::rollout::{RolloutBuffers, simulate_with};
use mppi_core::theorem1::ImportanceTerms;
use mppi_core::{MppiParams, Plan, ReferenceEngine, RolloutEngine, Weighting};
use nalgebra::{SMatrix, SVector};

use crate::reference::Unicycle;

const VECTORS: &str = include_str!("../reference/vectors.txt");

fn vectors() -> HashMap<&'static str, Vec<f64>> {
    VECTORS
        .lines()
        .filter(|l| !l.starts_with('#') && !l.is_empty())
        .map(|l| {
            let mut it = l.split_ascii_whitespace();
            let name = it.next().unwrap();
            (name, it.map(|v| v.parse::<f64>().unwrap()).collect())
        })
        .collect()
}

fn assert_close(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!((g - w).abs() <= tol, "{what}[{i}]: {g} vs {w}");
    }
}

fn theorem1_case<const NC: usize>(v: &HashMap<&str, Vec<f64>>, tag: &str) {
    let get = |k: &str| &v[format!("{tag}.{k}").as_str()];
    let sigma = SMatrix::<f64, NC, NC>::from_row_slice(get("sigma"));
    let a = SMatrix::<f64, NC, NC>::from_row_slice(get("a"));
    let z = SVector::<f64, NC>::from_column_slice(get("z"));
    let mu = SVector::<f64, NC>::from_column_slice(get("mu"));
    let dt = get("dt")[0];
    let terms = ImportanceTerms::new(&sigma, &a).unwrap();
    assert_close(&[terms.q(&z, &mu)], get("q"), 1e-9, tag);
    assert_close(&[terms.log_det_a()], get("log_det_a"), 1e-12, tag);
    assert_close(&[terms.log_ratio(&z, &mu, dt)], get("log_ratio"), 1e-9, tag);
}

#[test]
fn theorem1_matches_numpy() {
    let v = vectors();
    let mut cases = 0;
    for c in 0..3 {
        theorem1_case::<1>(&v, &format!("theorem1.n1.c{c}"));
        theorem1_case::<2>(&v, &format!("theorem1.n2.c{c}"));
        theorem1_case::<3>(&v, &format!("theorem1.n3.c{c}"));
        theorem1_case::<4>(&v, &format!("theorem1.n4.c{c}"));
        cases += 4;
    }
    assert_eq!(cases, 12);
}

const K: usize = 16;
const N: usize = 8;
const NU: usize = 2;

fn iteration_params(v: &HashMap<&str, Vec<f64>>, weighting: Weighting) -> MppiParams<f64, NU> {
    let p = &v["iteration.params"];
    let mut params = MppiParams::<f64, NU>::isotropic(p[0], p[1], p[2], K, 1.0);
    params.noise_cov = SMatrix::from_row_slice(&v["iteration.sigma"]);
    let b = v["iteration.u_bound1"][0];
    params.u_min[1] = -b;
    params.u_max[1] = b;
    params.weighting = weighting;
    params
}

fn start_plan(v: &HashMap<&str, Vec<f64>>) -> Plan<f64, NU, N> {
    let p = &v["iteration.plan"];
    Plan::from_steps(core::array::from_fn(|i| {
        SVector::from_column_slice(&p[i * NU..(i + 1) * NU])
    }))
}

fn flat(plan: &Plan<f64, NU, N>) -> Vec<f64> {
    plan.iter().flat_map(|u| u.iter().copied()).collect()
}

#[test]
fn one_iteration_matches_numpy() {
    let v = vectors();
    let model = Unicycle {
        floor: v["iteration.params"][3],
    };
    let x0 = SVector::<f64, 3>::from_column_slice(&v["iteration.x0"]);
    let tensor = NoiseTensor::<f64, NU, N>::new(&v["iteration.eps"]).unwrap();
    assert_eq!(tensor.rollouts(), K);

    // The rollouts: perturbations and cost-to-go.
    let cfg = iteration_params(&v, Weighting::Total).validate(N).unwrap();
    let mut buf = RolloutBuffers::<f64, NU, N>::default();
    for k in 0..K {
        simulate_with(
            &model,
            &model,
            &cfg,
            &tensor,
            &x0,
            0.0,
            &start_plan(&v),
            0,
            k as u32,
            &mut buf,
        )
        .unwrap();
        let du: Vec<f64> = buf
            .perturbations
            .iter()
            .flat_map(|d| d.iter().copied())
            .collect();
        assert_close(
            &du,
            &v["iteration.du"][k * N * NU..(k + 1) * N * NU],
            1e-12,
            "du",
        );
        assert_close(
            &buf.cost_to_go,
            &v["iteration.cost_to_go"][k * N..(k + 1) * N],
            1e-10,
            "cost-to-go",
        );
    }

    // Both weightings through the engine.
    for (weighting, key) in [
        (Weighting::Total, "iteration.plan_total"),
        (Weighting::CostToGo, "iteration.plan_cost_to_go"),
    ] {
        let cfg = iteration_params(&v, weighting).validate(N).unwrap();
        let mut engine = ReferenceEngine::<_, _, f64, NU, N, _>::with_noise(model, model, tensor);
        let mut plan = start_plan(&v);
        let status = engine.improve(&cfg, &x0, 0.0, &mut plan, 0).unwrap();
        assert_close(&flat(&plan), &v[key], 1e-10, key);
        assert_close(
            &[status.effective_samples],
            &v["iteration.ess_total"],
            1e-9,
            "ESS",
        );
    }
}

/// The noise contract: numpy's step-by-step `np.float32` Box-Muller and its PCG words, against
/// the core's streams and `box_muller`, bit for bit (and the Rust reference written from the
/// same page).
#[test]
fn seeded_normals_match_numpy_bit_for_bit() {
    use mppi_core::noise::{NormalStream, box_muller, rollout_rng};
    use rand_core::Rng;
    let v = vectors();
    let cases = [
        (7u64, 3u64, 5u32),
        (0, 0, 0),
        (u64::MAX, 1 << 40, u32::MAX),
        (42, 1, 1000),
    ];
    for (seed, it, k) in cases {
        let tag = format!("noise.s{seed}.i{it}.k{k}");
        let mut rng = rollout_rng(seed, it, k);
        let words: Vec<f64> = (0..8).map(|_| f64::from(rng.next_u32())).collect();
        assert_eq!(words, v[format!("{tag}.words").as_str()], "{tag}");
        let want = &v[format!("{tag}.normals").as_str()];
        let mut s = NormalStream::<f32>::new(seed, it, k);
        for (i, w) in want.iter().enumerate() {
            let z = s.next_normal();
            assert_eq!(
                f64::from(z).to_bits(),
                w.to_bits(),
                "{tag}[{i}]: {z} vs {w}"
            );
        }
        let reference = crate::reference::seeded::normals(seed, it, k, want.len());
        assert_eq!(&reference, want, "{tag}: the Rust reference");
    }
    let words = &v["noise.edge.words"];
    let want = &v["noise.edge.normals"];
    for (i, ab) in words.chunks(2).enumerate() {
        let (a, b) = (ab[0] as u32, ab[1] as u32);
        let (z0, z1) = box_muller(a, b);
        let (r0, r1) = crate::reference::seeded::pair(a, b);
        for (got, r, w) in [(z0, r0, want[2 * i]), (z1, r1, want[2 * i + 1])] {
            assert_eq!(
                f64::from(got).to_bits(),
                w.to_bits(),
                "edge {a:#x} {b:#x}: {got} vs {w}"
            );
            assert_eq!(r.to_bits(), got.to_bits(), "edge {a:#x} {b:#x}: reference");
        }
    }
}
