//! Statistical quality of the seeded standard normals (`mppi_core::noise`, docs/noise.md).
//!
//! Every expected value comes from the normal law (`libm::erfc` for its tails), never from the
//! generator; each tolerance is a multiple of the statistic's standard error (or a critical
//! value) for the sample size, so each test fails for a generator that is wrong at that size.
//! Release builds (CI's `cargo test --workspace --release`) use `10^7` samples (`10^8` for the
//! tails); debug builds one tenth, with tolerances that follow the size.
//!
//! Known and stated: `u1 >= 2^-24` bounds `|z|` by `sqrt(48 ln 2) = 5.768`, so the law's mass
//! beyond it (`8.0e-9`) is missing; the tail tests below stay inside that radius.

use mppi_core::noise::NormalStream;

/// Rollouts and normals per rollout of the main sample (`K x M`).
fn shape() -> (u32, usize) {
    if cfg!(debug_assertions) {
        (100, 10_000)
    } else {
        (1_000, 10_000)
    }
}

/// The same seeded streams the controller uses: rollout `k` of iteration 17 under seed 2026.
fn sample() -> Vec<Vec<f64>> {
    let (k, m) = shape();
    (0..k)
        .map(|k| {
            let mut s = NormalStream::<f32>::new(2026, 17, k);
            (0..m).map(|_| f64::from(s.next_normal())).collect()
        })
        .collect()
}

/// Five standard errors: a correct generator fails one such check with probability `6e-7`.
const Z: f64 = 5.0;

fn phi(x: f64) -> f64 {
    0.5 * libm::erfc(-x / core::f64::consts::SQRT_2)
}

fn pearson(pairs: impl Iterator<Item = (f64, f64)>) -> (f64, f64) {
    let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (x, y) in pairs {
        n += 1.0;
        sx += x;
        sy += y;
        sxx += x * x;
        syy += y * y;
        sxy += x * y;
    }
    let cov = sxy / n - (sx / n) * (sy / n);
    let vx = sxx / n - (sx / n) * (sx / n);
    let vy = syy / n - (sy / n) * (sy / n);
    (cov / (vx * vy).sqrt(), n)
}

#[test]
fn first_four_moments_match_the_standard_normal() {
    let all: Vec<f64> = sample().into_iter().flatten().collect();
    let n = all.len() as f64;
    let mean = all.iter().sum::<f64>() / n;
    let central = |p: i32| all.iter().map(|z| (z - mean).powi(p)).sum::<f64>() / n;
    let (m2, m3, m4) = (central(2), central(3), central(4));
    let skew = m3 / m2.powf(1.5);
    let excess = m4 / (m2 * m2) - 3.0;
    // Standard errors under N(0, 1): 1/sqrt(n), sqrt(2/n), sqrt(6/n), sqrt(24/n).
    let checks = [
        ("mean", mean, 0.0, (1.0 / n).sqrt()),
        ("variance", m2, 1.0, (2.0 / n).sqrt()),
        ("skewness", skew, 0.0, (6.0 / n).sqrt()),
        ("excess kurtosis", excess, 0.0, (24.0 / n).sqrt()),
    ];
    for (name, got, want, se) in checks {
        println!(
            "{name}: {got:.6} (want {want}, standard error {se:.2e}, {:.2} se)",
            (got - want) / se
        );
        assert!(
            (got - want).abs() <= Z * se,
            "{name}: {got} vs {want} +- {Z} x {se:e}"
        );
    }
}

#[test]
fn kolmogorov_smirnov_against_the_normal_cdf() {
    let mut all: Vec<f64> = sample().into_iter().flatten().collect();
    all.sort_by(f64::total_cmp);
    let n = all.len() as f64;
    let mut d = 0.0f64;
    let mut i = 0;
    while i < all.len() {
        // Ties (the normals are f32 on a grid): the empirical CDF jumps once per distinct value.
        let mut j = i;
        while j < all.len() && all[j] == all[i] {
            j += 1;
        }
        let f = phi(all[i]);
        d = d.max(f - i as f64 / n).max(j as f64 / n - f);
        i = j;
    }
    // Kolmogorov's limit law: P(sqrt(n) D > 1.9495) = 0.001.
    let critical = 1.9495 / n.sqrt();
    println!(
        "KS: D = {d:.3e}, sqrt(n) D = {:.3} (critical 1.9495 at alpha 0.001, n = {n})",
        d * n.sqrt()
    );
    assert!(d < critical, "D = {d:e} >= {critical:e}");
}

#[test]
fn tail_frequencies_beyond_four_and_five_sigma() {
    // A larger sample, counted on the fly: 10^8 normals in release.
    let (k, m) = if cfg!(debug_assertions) {
        (100u32, 100_000usize)
    } else {
        (1_000, 100_000)
    };
    let (mut beyond4, mut beyond5, mut largest) = (0u64, 0u64, 0.0f32);
    for k in 0..k {
        let mut s = NormalStream::<f32>::new(99, 1, k);
        for _ in 0..m {
            let z = s.next_normal().abs();
            beyond4 += u64::from(z > 4.0);
            beyond5 += u64::from(z > 5.0);
            largest = largest.max(z);
        }
    }
    let n = f64::from(k) * m as f64;
    for (t, count) in [(4.0, beyond4), (5.0, beyond5)] {
        let p = 2.0 * phi(-t);
        let mean = n * p;
        let sd = (n * p * (1.0 - p)).sqrt();
        println!(
            "|z| > {t}: {count} of {n} (binomial mean {mean:.1}, sd {sd:.1}, {:.2} sd)",
            (count as f64 - mean) / sd
        );
        assert!(
            (count as f64 - mean).abs() <= Z * sd,
            "|z| > {t}: {count}, expected {mean} +- {Z} x {sd}"
        );
    }
    // The truncation the contract states: no normal beyond sqrt(-2 ln 2^-24).
    let radius = (48.0 * core::f64::consts::LN_2).sqrt();
    println!("largest |z| = {largest} (bound {radius:.5})");
    assert!(f64::from(largest) <= radius + 1e-6);
}

#[test]
fn no_correlation_within_a_stream_or_between_neighbouring_rollouts() {
    let s = sample();
    // Z standard errors of a correlation of m uncorrelated pairs: Z / sqrt(m).
    let check = |name: &str, (r, m): (f64, f64)| {
        println!(
            "{name}: r = {r:.2e} over {m} pairs ({:.2} se)",
            r * m.sqrt()
        );
        assert!(r.abs() <= Z / m.sqrt(), "{name}: r = {r:e} over {m} pairs");
    };
    // Consecutive normals: within a Box-Muller pair (z0, z1), and across pairs (z1, next z0).
    let within = |row: &Vec<f64>| {
        row.chunks_exact(2)
            .map(|p| (p[0], p[1]))
            .collect::<Vec<_>>()
    };
    check(
        "consecutive, within a pair",
        pearson(s.iter().flat_map(within)),
    );
    check(
        "consecutive, across pairs",
        pearson(s.iter().flat_map(|row| {
            row[1..]
                .chunks_exact(2)
                .map(|p| (p[0], p[1]))
                .collect::<Vec<_>>()
        })),
    );
    // Independence, not only zero correlation: the squares of a pair (one radius) must not
    // correlate either (they would for a wrong angle or a radius shared across pairs).
    check(
        "squares within a pair",
        pearson(s.iter().flat_map(within).map(|(a, b)| (a * a, b * b))),
    );
    check(
        "lag 2 (same position of the next pair)",
        pearson(
            s.iter()
                .flat_map(|row| row.iter().zip(&row[2..]).map(|(a, b)| (*a, *b))),
        ),
    );
    // Neighbouring rollouts k and k + 1 at the same index (the streams the engines run side by
    // side), and the same for the squares.
    let neighbours = || {
        s.windows(2)
            .flat_map(|w| w[0].iter().zip(&w[1]).map(|(a, b)| (*a, *b)))
    };
    check("neighbouring rollouts", pearson(neighbours()));
    check(
        "neighbouring rollouts, squares",
        pearson(neighbours().map(|(a, b)| (a * a, b * b))),
    );
}
