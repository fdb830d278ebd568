//! The Savitzky-Golay smoother (`mppi_core::smooth`) against published coefficients and against
//! a direct least-squares fit written here (monomials on the centred integer abscissa, normal
//! equations solved by Gaussian elimination), apart from the core's orthogonal-basis
//! construction.

use mppi_core::{ParamError, Plan, Real, SavitzkyGolay};
use nalgebra::SVector;
use proptest::prelude::*;

use crate::common::config;

/// The value at `at` of the degree-`p` least-squares polynomial through `(xs, ys)`: the normal
/// equations `V^T V a = V^T y` of the monomial basis, by Gaussian elimination with partial
/// pivoting.
fn fit_value(xs: &[f64], ys: &[f64], p: usize, at: f64) -> f64 {
    let n = p + 1;
    let mut a = vec![vec![0.0; n + 1]; n];
    for r in 0..n {
        for c in 0..n {
            a[r][c] = xs.iter().map(|x| x.powi((r + c) as i32)).sum();
        }
        a[r][n] = xs.iter().zip(ys).map(|(x, y)| x.powi(r as i32) * y).sum();
    }
    for c in 0..n {
        let piv = (c..n)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap();
        a.swap(c, piv);
        for r in c + 1..n {
            let f = a[r][c] / a[c][c];
            for k in c..=n {
                a[r][k] -= f * a[c][k];
            }
        }
    }
    let mut coef = vec![0.0; n];
    for r in (0..n).rev() {
        let s: f64 = (r + 1..n).map(|k| a[r][k] * coef[k]).sum();
        coef[r] = (a[r][n] - s) / a[r][r];
    }
    coef.iter().rev().fold(0.0, |acc, c| acc * at + c)
}

/// Row `j` of the window-`w` order-`p` smoother, from the direct fit to unit impulses.
fn direct_rows(w: usize, p: usize) -> Vec<Vec<f64>> {
    let xs: Vec<f64> = (0..w).map(|i| i as f64 - (w / 2) as f64).collect();
    (0..w)
        .map(|j| {
            (0..w)
                .map(|k| {
                    let mut e = vec![0.0; w];
                    e[k] = 1.0;
                    fit_value(&xs, &e, p, xs[j])
                })
                .collect()
        })
        .collect()
}

/// The smoothed sequence by definition: at every step the fit to the `w` samples nearest it
/// (the centred window, moved inside the sequence at the ends), evaluated at that step.
fn direct_smooth(data: &[f64], w: usize, p: usize) -> Vec<f64> {
    let (n, h) = (data.len(), w / 2);
    (0..n)
        .map(|t| {
            let start = if t < h {
                0
            } else if t + h >= n {
                n - w
            } else {
                t - h
            };
            // The abscissa centred on the window, for the normal equations' conditioning.
            let mid = (start + h) as f64;
            let xs: Vec<f64> = (start..start + w).map(|i| i as f64 - mid).collect();
            fit_value(&xs, &data[start..start + w], p, t as f64 - mid)
        })
        .collect()
}

fn assert_close(got: f64, want: f64, tol: f64, what: &str) {
    assert!(
        (got - want).abs() <= tol * (1.0 + want.abs()),
        "{what}: got {got}, want {want}"
    );
}

fn check_rows<T: Real, const W: usize>(p: usize, tol: f64) {
    let sg = SavitzkyGolay::<T, W>::new(p).unwrap();
    assert_eq!(sg.order(), p);
    let want = direct_rows(W, p);
    for (j, (row, want_row)) in sg.coefficients().iter().zip(&want).enumerate() {
        for (k, (c, w)) in row.iter().zip(want_row).enumerate() {
            assert_close(c.to_f64(), *w, tol, &format!("W={W} p={p} row {j} col {k}"));
        }
    }
}

#[test]
fn every_row_matches_a_direct_least_squares_fit() {
    macro_rules! both {
        ($w:literal, $p:expr) => {
            check_rows::<f64, $w>($p, 1e-11);
            check_rows::<f32, $w>($p, 2e-6);
        };
    }
    both!(3, 0);
    both!(3, 1);
    both!(5, 2);
    both!(5, 3);
    both!(5, 4);
    both!(7, 2);
    both!(7, 3);
    both!(9, 4);
    both!(11, 0);
    both!(11, 5);
    both!(13, 6);
}

#[test]
fn coefficients_equal_the_published_tables() {
    // Centred rows: Savitzky and Golay (1964), corrected by Steinier et al. (1972).
    let centred = |sg: &SavitzkyGolay<f64, 5>, num: [f64; 5], den: f64| {
        for (g, n) in sg.coefficients()[2].iter().zip(num) {
            assert_close(*g, n / den, 1e-14, "centred row");
        }
    };
    let quadratic = SavitzkyGolay::<f64, 5>::new(2).unwrap();
    centred(&quadratic, [-3.0, 12.0, 17.0, 12.0, -3.0], 35.0);
    // An odd order keeps the centred row of the even order below it.
    centred(
        &SavitzkyGolay::new(3).unwrap(),
        [-3.0, 12.0, 17.0, 12.0, -3.0],
        35.0,
    );
    let seven: [(usize, [f64; 7], f64); 2] = [
        (2, [-2.0, 3.0, 6.0, 7.0, 6.0, 3.0, -2.0], 21.0),
        (4, [5.0, -30.0, 75.0, 131.0, 75.0, -30.0, 5.0], 231.0),
    ];
    for (p, num, den) in seven {
        let sg = SavitzkyGolay::<f64, 7>::new(p).unwrap();
        for (g, n) in sg.coefficients()[3].iter().zip(num) {
            assert_close(*g, n / den, 1e-14, "7-point centred row");
        }
    }
    // Edge rows of the 5-point quadratic (Gorry 1990): the fit's value at the first two steps.
    let edges: [[f64; 5]; 2] = [[31.0, 9.0, -3.0, -5.0, 3.0], [9.0, 13.0, 12.0, 6.0, -5.0]];
    for (j, e) in edges.iter().enumerate() {
        for (k, n) in e.iter().enumerate() {
            assert_close(
                quadratic.coefficients()[j][k],
                n / 35.0,
                1e-14,
                "leading edge",
            );
            // The trailing rows are the leading ones reversed.
            assert_close(
                quadratic.coefficients()[4 - j][4 - k],
                n / 35.0,
                1e-14,
                "trailing edge",
            );
        }
    }
    let q32 = SavitzkyGolay::<f32, 5>::new(2).unwrap();
    for (g, n) in q32.coefficients()[2]
        .iter()
        .zip([-3.0, 12.0, 17.0, 12.0, -3.0])
    {
        assert_close(f64::from(*g), n / 35.0, 1e-7, "f32 centred row");
    }
}

fn assert_projection<const W: usize>(p: usize, tol: f64) {
    let c = *SavitzkyGolay::<f64, W>::new(p).unwrap().coefficients();
    let mut trace = 0.0;
    for j in 0..W {
        trace += c[j][j];
        for k in 0..W {
            assert_close(
                c[j][k],
                c[k][j],
                tol,
                &format!("W={W} p={p} symmetry {j},{k}"),
            );
            let sq: f64 = (0..W).map(|m| c[j][m] * c[m][k]).sum();
            assert_close(
                sq,
                c[j][k],
                tol,
                &format!("W={W} p={p} idempotence {j},{k}"),
            );
        }
    }
    // A projection's trace is its rank: the p + 1 polynomials of degree <= p.
    assert_close(trace, (p + 1) as f64, tol, &format!("W={W} p={p} trace"));
}

#[test]
fn rows_form_the_projection_onto_the_polynomials_up_to_high_orders() {
    for p in [0, 1, 6, 12, 20, 24] {
        assert_projection::<25>(p, 1e-12);
    }
    for p in [0, 3, 20, 40, 50] {
        assert_projection::<51>(p, 1e-12);
    }
}

fn assert_identity<const W: usize>() {
    let sg = SavitzkyGolay::<f64, W>::new(W - 1).unwrap();
    for (j, row) in sg.coefficients().iter().enumerate() {
        for (k, c) in row.iter().enumerate() {
            let want = if j == k { 1.0 } else { 0.0 };
            assert!((c - want).abs() < 1e-12, "W={W} ({j},{k}) = {c}");
        }
    }
}

#[test]
fn the_interpolating_order_keeps_every_sample() {
    assert_identity::<3>();
    assert_identity::<9>();
    assert_identity::<31>();
    assert_identity::<51>();
    assert_identity::<101>();
}

fn assert_rows_sum_to_one<T: Real, const W: usize>(tol: f64) {
    for p in 0..W {
        let sg = SavitzkyGolay::<T, W>::new(p).unwrap();
        for (j, row) in sg.coefficients().iter().enumerate() {
            let s: f64 = row.iter().map(|c| c.to_f64()).sum();
            assert_close(s, 1.0, tol, &format!("W={W} p={p} row {j}"));
        }
    }
}

#[test]
fn each_row_sums_to_one() {
    assert_rows_sum_to_one::<f64, 3>(1e-13);
    assert_rows_sum_to_one::<f64, 7>(1e-13);
    assert_rows_sum_to_one::<f64, 15>(1e-12);
    assert_rows_sum_to_one::<f32, 5>(1e-5);
    assert_rows_sum_to_one::<f32, 11>(1e-5);
    // Order 0 is the moving average, at the ends too.
    let avg = SavitzkyGolay::<f64, 11>::new(0).unwrap();
    for row in avg.coefficients() {
        for c in row {
            assert_close(*c, 1.0 / 11.0, 1e-14, "moving average");
        }
    }
}

#[test]
fn an_even_or_short_window_is_refused_naming_the_field() {
    fn refused<const W: usize>(order: usize) {
        let err = SavitzkyGolay::<f64, W>::new(order).unwrap_err();
        assert_eq!(
            err,
            ParamError::OutOfRange {
                field: "smoothing.window",
                value: W as f64,
                allowed: "odd, >= 3",
            },
            "W={W}"
        );
        assert!(err.to_string().contains("smoothing.window"), "{err}");
    }
    refused::<0>(0);
    refused::<1>(0);
    refused::<2>(0);
    refused::<2>(1);
    refused::<4>(0);
    refused::<4>(10); // the window is checked first
    refused::<6>(2);
    refused::<10>(3);
    assert!(SavitzkyGolay::<f64, 3>::new(0).is_ok());
    assert!(SavitzkyGolay::<f32, 5>::new(0).is_ok());
    assert!(SavitzkyGolay::<f64, 7>::new(0).is_ok());
}

#[test]
fn an_order_outside_zero_to_window_minus_one_is_refused_naming_the_field() {
    for order in [5, 6, 100, usize::MAX] {
        let err = SavitzkyGolay::<f64, 5>::new(order).unwrap_err();
        assert_eq!(
            err,
            ParamError::CountOutOfRange {
                field: "smoothing.order",
                value: order as u64,
                min: 0,
                max: 4,
            }
        );
        assert!(err.to_string().contains("smoothing.order"), "{err}");
    }
    assert!(matches!(
        SavitzkyGolay::<f32, 3>::new(3),
        Err(ParamError::CountOutOfRange { max: 2, .. })
    ));
    for order in 0..5 {
        assert_eq!(SavitzkyGolay::<f64, 5>::new(order).unwrap().order(), order);
    }
}

#[test]
fn the_first_control_keeps_a_ramp_where_padding_would_flatten_it() {
    // u_t = t: a ramp passes unchanged, u_0 included. Padding with the edge value would give
    // the centred filter at t = 0 a window (0, 0, 0, 1, 2), whose value is above 0.
    let sg = SavitzkyGolay::<f64, 5>::new(2).unwrap();
    let mut ramp: [f64; 10] = core::array::from_fn(|t| t as f64);
    assert!(sg.apply_array(&mut ramp));
    for (t, u) in ramp.iter().enumerate() {
        assert!((u - t as f64).abs() < 1e-12, "step {t}: {u}");
    }
    let padded: f64 = [0.0, 0.0, 0.0, 1.0, 2.0]
        .iter()
        .zip(&sg.coefficients()[2])
        .map(|(x, c)| x * c)
        .sum();
    assert!(padded > 0.05, "{padded}");
}

/// A polynomial of degree `coef.len() - 1` in `2 t / (n - 1) - 1`, at `t`.
fn poly(coef: &[f64], t: usize, n: usize) -> f64 {
    let u = 2.0 * t as f64 / (n - 1) as f64 - 1.0;
    coef.iter().rev().fold(0.0, |acc, c| acc * u + c)
}

/// Two channels, each a polynomial of degree `<= p`, pass through `apply` unchanged.
fn reproduces<T: Real, const W: usize, const N: usize>(p: usize, a: &[f64], b: &[f64], tol: f64) {
    let sg = SavitzkyGolay::<T, W>::new(p).unwrap();
    let (a, b) = (&a[..=p], &b[..=p]);
    let steps: [SVector<T, 2>; N] =
        core::array::from_fn(|t| SVector::<T, 2>::new(T::c(poly(a, t, N)), T::c(poly(b, t, N))));
    let mut plan = Plan::from_steps(steps);
    assert!(sg.apply(&mut plan));
    for (t, u) in plan.iter().enumerate() {
        let what = format!("W={W} N={N} p={p} step {t}");
        assert_close(u[0].to_f64(), poly(a, t, N), tol, &what);
        assert_close(u[1].to_f64(), poly(b, t, N), tol, &what);
    }
}

/// `apply` on a two-channel plan and `apply_array` on a sequence, against the direct fit.
fn matches_direct<T: Real, const W: usize, const N: usize>(
    p: usize,
    x: &[f64],
    y: &[f64],
    tol: f64,
) {
    let sg = SavitzkyGolay::<T, W>::new(p).unwrap();
    let steps: [SVector<T, 2>; N] =
        core::array::from_fn(|t| SVector::<T, 2>::new(T::c(x[t]), T::c(y[t])));
    let mut plan = Plan::from_steps(steps);
    assert!(sg.apply(&mut plan));
    let (wx, wy) = (direct_smooth(&x[..N], W, p), direct_smooth(&y[..N], W, p));
    for (t, u) in plan.iter().enumerate() {
        let what = format!("W={W} N={N} p={p} step {t}");
        assert_close(u[0].to_f64(), wx[t], tol, &what);
        assert_close(u[1].to_f64(), wy[t], tol, &what);
    }
    let mut seq: [T; N] = core::array::from_fn(|t| T::c(x[t]));
    assert!(sg.apply_array(&mut seq));
    for (t, v) in seq.iter().enumerate() {
        assert_close(
            v.to_f64(),
            wx[t],
            tol,
            &format!("array W={W} N={N} p={p} step {t}"),
        );
    }
}

fn unchanged<T: Real, const W: usize, const N: usize>(p: usize, x: &[f64]) {
    let sg = SavitzkyGolay::<T, W>::new(p).unwrap();
    let steps: [SVector<T, 2>; N] =
        core::array::from_fn(|t| SVector::<T, 2>::new(T::c(x[t]), T::c(-x[t])));
    let mut plan = Plan::from_steps(steps);
    assert!(!sg.apply(&mut plan));
    assert_eq!(plan, Plan::from_steps(steps));
    let mut seq: [T; N] = core::array::from_fn(|t| T::c(x[t]));
    let before = seq;
    assert!(!sg.apply_array(&mut seq));
    assert_eq!(seq, before);
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn polynomials_up_to_the_order_pass_unchanged_at_every_step(
        a in prop::collection::vec(-1.0f64..1.0, 9),
        b in prop::collection::vec(-1.0f64..1.0, 9),
        p5 in 0usize..5, p7 in 0usize..7, p9 in 0usize..9,
    ) {
        reproduces::<f64, 5, 5>(p5, &a, &b, 1e-11);
        reproduces::<f64, 5, 17>(p5, &a, &b, 1e-11);
        reproduces::<f64, 7, 24>(p7, &a, &b, 1e-11);
        reproduces::<f64, 9, 9>(p9, &a, &b, 1e-10);
        reproduces::<f64, 9, 30>(p9, &a, &b, 1e-10);
        reproduces::<f32, 5, 12>(p5, &a, &b, 1e-5);
        reproduces::<f32, 7, 7>(p7, &a, &b, 1e-5);
        reproduces::<f32, 9, 20>(p9, &a, &b, 1e-4);
    }

    #[test]
    fn smoothing_is_the_direct_fit_around_every_step(
        x in prop::collection::vec(-10.0f64..10.0, 24),
        y in prop::collection::vec(-10.0f64..10.0, 24),
        p3 in 0usize..3, p5 in 0usize..5, p7 in 0usize..7, p9 in 0usize..9,
    ) {
        matches_direct::<f64, 3, 8>(p3, &x, &y, 1e-11);
        matches_direct::<f64, 5, 5>(p5, &x, &y, 1e-11);
        matches_direct::<f64, 5, 6>(p5, &x, &y, 1e-11);
        matches_direct::<f64, 5, 16>(p5, &x, &y, 1e-11);
        matches_direct::<f64, 7, 24>(p7, &x, &y, 1e-10);
        matches_direct::<f64, 9, 11>(p9, &x, &y, 1e-9);
        matches_direct::<f32, 5, 13>(p5, &x, &y, 1e-5);
        matches_direct::<f32, 7, 7>(p7, &x, &y, 1e-5);
        matches_direct::<f32, 9, 24>(p9, &x, &y, 1e-4);
    }

    #[test]
    fn smoothing_is_linear(
        x in prop::collection::vec(-10.0f64..10.0, 20),
        y in prop::collection::vec(-10.0f64..10.0, 20),
        alpha in -3.0f64..3.0, beta in -3.0f64..3.0, p in 0usize..7,
    ) {
        let sg = SavitzkyGolay::<f64, 7>::new(p).unwrap();
        let mut sx: [f64; 20] = core::array::from_fn(|t| x[t]);
        let mut sy: [f64; 20] = core::array::from_fn(|t| y[t]);
        let mut sc: [f64; 20] = core::array::from_fn(|t| alpha * x[t] + beta * y[t]);
        prop_assert!(sg.apply_array(&mut sx) && sg.apply_array(&mut sy) && sg.apply_array(&mut sc));
        for t in 0..20 {
            let want = alpha * sx[t] + beta * sy[t];
            prop_assert!((sc[t] - want).abs() <= 1e-10 * (1.0 + want.abs()), "step {t}");
        }
    }

    #[test]
    fn a_plan_shorter_than_the_window_is_left_unchanged(
        x in prop::collection::vec(-10.0f64..10.0, 10),
        p5 in 0usize..5, p11 in 0usize..11,
    ) {
        unchanged::<f64, 5, 0>(p5, &x);
        unchanged::<f64, 5, 1>(p5, &x);
        unchanged::<f64, 5, 4>(p5, &x);
        unchanged::<f32, 11, 10>(p11, &x);
    }
}
