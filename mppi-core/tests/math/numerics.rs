//! f32 cost accumulation at the paper's temperature (lambda = 1e-4) against an f64 reference.
//!
//! Costs near 2e3 (the cart-pole hanging down: 500 (1 + cos 0)^2 = 2000 per second) summed over
//! N = 50 steps of dt = 0.02 in f32 carry rounding of several lambda, which moves the weights.
//! This measures three accumulations of the same f64 step costs (plain f32, Kahan f32 as the
//! core's rollout uses, and f64) by the total-variation distance of the resulting weights from
//! the f64 weights; `cargo test -p mppi-tests --test numerics -- --nocapture` prints the table
//! quoted in docs/numerics.md.

use crate::common::softmin_ref;
use mppi_core::rollout::KahanSum;
use mppi_core::update::softmin_weights;

const K: usize = 1024;
const N: usize = 50;
const DT: f64 = 0.02;
const LAMBDA: f64 = 1e-4;

/// Step costs `dt * q` of K synthetic rollouts: a common swing-down profile near 2e3 plus small
/// rollout-specific deviations, from a fixed splitmix64 stream.
fn step_costs(spread: f64) -> Vec<[f64; N]> {
    let mut s = 12345u64;
    let mut uniform = || {
        s = mppi_core::noise::splitmix64(s);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..K)
        .map(|_| {
            let mut row = [0.0; N];
            for (i, c) in row.iter_mut().enumerate() {
                let q = 2000.0 - 10.0 * i as f64 + spread * (uniform() - 0.5);
                *c = DT * q;
            }
            row
        })
        .collect()
}

fn tv(a: &[f64], b: &[f64]) -> f64 {
    0.5 * a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>()
}

struct Errors {
    naive: f64,
    kahan: f64,
}

fn measure(spread: f64) -> Errors {
    let rows = step_costs(spread);
    let exact: Vec<f64> = rows.iter().map(|r| r.iter().sum()).collect();
    let naive: Vec<f32> = rows
        .iter()
        .map(|r| r.iter().fold(0.0f32, |s, c| s + *c as f32))
        .collect();
    let kahan: Vec<f32> = rows
        .iter()
        .map(|r| {
            let mut k = KahanSum::new(0.0f32);
            for c in r {
                k.add(*c as f32);
            }
            k.value()
        })
        .collect();
    let w_ref = softmin_ref(&exact, LAMBDA);
    let weights = |costs: &[f32]| {
        let mut w = vec![0.0f32; K];
        softmin_weights(costs, LAMBDA as f32, &mut w);
        w.iter().map(|v| f64::from(*v)).collect::<Vec<f64>>()
    };
    Errors {
        naive: tv(&weights(&naive), &w_ref),
        kahan: tv(&weights(&kahan), &w_ref),
    }
}

#[test]
fn kahan_f32_weights_track_f64_far_better_than_a_plain_sum() {
    println!("| per-step spread of q | TV(plain f32, f64) | TV(Kahan f32, f64) |");
    println!("|---|---|---|");
    for spread in [0.005, 0.02, 0.05, 0.2, 0.5, 5.0] {
        let e = measure(spread);
        println!("| {spread} | {:.3e} | {:.3e} |", e.naive, e.kahan);
        assert!(
            e.kahan <= e.naive + 1e-12,
            "spread {spread}: Kahan {} > plain {}",
            e.kahan,
            e.naive
        );
    }
    // Where the best rollouts' totals differ by tens of lambda the plain f32 sum moves several
    // percent of the weight and the compensated sum under 0.1 %. Below that, both are limited by
    // the final f32 rounding of a ~2e3 total (half an ulp, 6e-5 = 0.6 lambda): use f64 there.
    let e = measure(0.05);
    assert!(e.kahan < 1e-3, "Kahan TV {}", e.kahan);
    assert!(
        e.naive > 50.0 * e.kahan,
        "plain {} vs Kahan {}",
        e.naive,
        e.kahan
    );
}

proptest::proptest! {
    #![proptest_config(crate::common::config())]

    /// The compensated f32 sum against an f64 sum of the same values, with terms both larger
    /// and smaller than the running sum (the two branches of Neumaier's update): within
    /// `2 eps |S| + n^2 eps^2 sum|x|` (its error bound), far below a plain f32 sum's error.
    #[test]
    fn compensated_f32_sum_stays_within_its_error_bound(
        terms in proptest::collection::vec((-1.0f32..1.0, 0i32..7), 2..200),
    ) {
        let xs: Vec<f32> = terms.iter().map(|(m, e)| m * 10f32.powi(*e - 2)).collect();
        let exact: f64 = xs.iter().map(|&x| f64::from(x)).sum();
        let abs_sum: f64 = xs.iter().map(|&x| f64::from(x).abs()).sum();
        let mut k = KahanSum::new(0.0f32);
        for &x in &xs {
            k.add(x);
        }
        let eps = f64::from(f32::EPSILON);
        let n = xs.len() as f64;
        let bound = 2.0 * eps * exact.abs() + n * n * eps * eps * abs_sum + f64::from(f32::MIN_POSITIVE);
        let err = (f64::from(k.value()) - exact).abs();
        proptest::prop_assert!(err <= bound, "error {err} above {bound}");
    }
}

/// The plan tolerance of `Real::fast_exp` (`fastmath::exp` in the `f32` weights).
///
/// The split API updates an `f32` and an `f64` controller from the same costs, chosen so that
/// every exponent `(c - min) / lambda` is exact in `f32` (integers 0..=36 with `lambda = 2^-10`),
/// and the same seeded normals (the contract's `f32` values, widened exactly for `f64`). What
/// differs is `exp` (within 1 ulp), the `f32` perturbations (1 ulp) and the `f32` weighted
/// sums. Stated tolerance: `|u_f32 - u_f64| <= 2^-20 (1 + max |du|)` per plan entry (about
/// 16 ulp of the perturbation scale). A wrong `exp` (a few ulp off everywhere, or a misplaced
/// exponent) exceeds it; the bound is checked against the measured worst case below.
#[test]
fn fast_exp_weights_move_the_plan_by_less_than_the_stated_tolerance() {
    use mppi_core::noise::PerturbationStream;
    use mppi_core::{Mppi, MppiParams};
    const NP: usize = 50;
    const KP: usize = 256;
    let lambda = 1.0 / 1024.0;
    let run = |cost_of: &dyn Fn(usize) -> f64| {
        let mut p32 = MppiParams::<f32, 1>::isotropic(lambda as f32, 10.0, 0.02, KP, 1.0);
        let mut p64 = MppiParams::<f64, 1>::isotropic(lambda, 10.0, 0.02, KP, 1.0);
        p32.seed = 77;
        p64.seed = 77;
        p32.weighting = mppi_core::Weighting::Total;
        p64.weighting = mppi_core::Weighting::Total;
        let mut m32 = Mppi::<f32, 2, 1, NP>::new(p32).unwrap();
        let mut m64 = Mppi::<f64, 2, 1, NP>::new(p64).unwrap();
        let (t32, t64) = (m32.begin(), m64.begin());
        for k in 0..KP {
            let c = cost_of(k);
            m32.feed_total(t32.iteration, k as u32, c as f32).unwrap();
            m64.feed_total(t64.iteration, k as u32, c).unwrap();
        }
        m32.finish();
        m64.finish();
        // The largest perturbation any rollout drew (the scale of the update).
        let cfg = m64.config();
        let mut du_max = 0.0f64;
        for k in 0..KP as u32 {
            let mut s = PerturbationStream::new(cfg, t64.iteration, k);
            for _ in 0..NP {
                du_max = du_max.max(s.next_raw()[0].abs());
            }
        }
        let worst = m32
            .plan()
            .iter()
            .zip(m64.plan().iter())
            .map(|(a, b)| (f64::from(a[0]) - b[0]).abs())
            .fold(0.0, f64::max);
        (worst, du_max)
    };
    let tol = |du_max: f64| (1.0 + du_max) / 1_048_576.0;
    let mut report = Vec::new();
    for (name, cost) in [
        (
            "37 levels",
            &(|k: usize| 1000.0 + (k % 37) as f64 * lambda) as &dyn Fn(usize) -> f64,
        ),
        ("a few near the best", &|k: usize| {
            1000.0 + ((k * 7919) % 256) as f64 * lambda / 8.0
        }),
        ("beyond the cutoff", &|k: usize| {
            1000.0 + (k % 64) as f64 * lambda
        }),
    ] {
        let (worst, du_max) = run(cost);
        report.push(format!(
            "{name}: worst {worst:.2e}, tolerance {:.2e} (max |du| {du_max:.1})",
            tol(du_max)
        ));
        assert!(
            worst <= tol(du_max),
            "{name}: {worst:e} > {:e}",
            tol(du_max)
        );
    }
    println!("{}", report.join("\n"));
}
