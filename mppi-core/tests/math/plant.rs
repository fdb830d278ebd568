//! The model written once (`mppi_core::plant`): the scalar trait on `f32`/`f64` against the
//! direct operations, the parameter struct's order, and `PlantModel`'s `Dynamics` and `Cost`
//! against the plant's functions written out by hand.

use mppi_core::nalgebra::{SMatrix, SVector, Vector2};
use mppi_core::plant::{ModelScalar, Of, Parameters, Plant, PlantCost, PlantModel, PlantParams};
use mppi_core::{Cost, Dynamics};
use proptest::prelude::*;

mppi_core::parameters! {
    /// Three constants with distinct defaults.
    pub struct TestParams / TestParamsOf {
        /// `a`.
        pub a = 1.5,
        /// `b`.
        pub b = -0.25,
        /// `c`.
        pub c = 4.0,
    }
}

/// `x = (x0, x1)`, two controls: `f = (x1, -a sin x0 + b x0 x1)`,
/// `G = [[0, c], [c, x0]]`, so both columns and both rows of `G` matter.
#[derive(Clone, Copy, Debug, Default)]
struct Affine<const CRASH: bool>(TestParams);

impl<const CRASH: bool> PlantParams for Affine<CRASH> {
    type Params = TestParams;
    const NAME: &'static str = "affine";
    fn params(&self) -> &TestParams {
        &self.0
    }
}

impl<const CRASH: bool> PlantCost<2> for Affine<CRASH> {
    const CAN_TERMINATE: bool = CRASH;
    fn running<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 2], step: S) -> S {
        p.a * x[0] * x[0] + p.c * step + x[1]
    }
    fn terminal<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 2]) -> S {
        p.b * x[1]
    }
    /// Holds for `x0 > 1` (and, were it asked, regardless of `CAN_TERMINATE`).
    fn terminated<S: ModelScalar>(_p: &Of<Self, S>, x: &[S; 2]) -> S::Mask {
        x[0].gt(S::constant(1.0))
    }
}

impl<const CRASH: bool> Plant<2, 2> for Affine<CRASH> {
    const ACTUATED_START: usize = 1;
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 2], u: &[S; 2], _t: S) -> [S; 2] {
        let (sin, _) = x[0].sincos();
        [
            x[1] + p.c * u[1],
            -p.a * sin + p.b * x[0] * x[1] + p.c * u[0] + x[0] * u[1],
        ]
    }
}

fn f_direct(p: &TestParams, x: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(x[1], -p.a * x[0].sin() + p.b * x[0] * x[1])
}

fn g_direct(p: &TestParams, x: &Vector2<f64>) -> SMatrix<f64, 2, 2> {
    SMatrix::<f64, 2, 2>::new(0.0, p.c, p.c, x[0])
}

#[test]
fn the_parameters_keep_their_order_and_defaults() {
    let p = TestParams::default();
    assert_eq!(TestParams::NAMES, &["a", "b", "c"]);
    assert_eq!(
        (p.value(0), p.value(1), p.value(2), p.value(3)),
        (Some(1.5), Some(-0.25), Some(4.0), None)
    );
    let mut seen = Vec::new();
    let lifted: TestParamsOf<f64> = p.lift(|i, v| {
        seen.push((i, v));
        v * 10.0 + i as f64
    });
    assert_eq!(seen, vec![(0, 1.5), (1, -0.25), (2, 4.0)]);
    assert_eq!((lifted.a, lifted.b, lifted.c), (15.0, -1.5, 42.0));
}

#[test]
fn the_plant_model_is_the_plants_field_cost_and_crash_test() {
    let p = TestParams {
        a: 2.0,
        b: 0.75,
        c: -3.0,
    };
    let model = PlantModel(Affine::<true>(p));
    assert_eq!(
        <PlantModel<Affine<true>> as Dynamics<f64, 2, 2>>::ACTUATED_START,
        1
    );
    for i in 0..50 {
        let s = f64::from(i);
        let x = Vector2::new((s * 0.7).sin() * 2.0, (s * 0.3).cos() * 3.0 - 1.0);
        let u = Vector2::new(s * 0.1 - 2.0, (s * 1.1).sin());
        let (f, g) = (f_direct(&p, &x), g_direct(&p, &x));
        let scale = 1.0 + f.amax() + g.amax();
        assert!((model.drift(&x, 0.0) - f).amax() <= 1e-14 * scale);
        assert!((model.control_matrix(&x, 0.0) - g).amax() <= 1e-14 * scale);
        let field = f + g * u;
        assert!((model.vector_field(&x, &u, 0.0) - field).amax() <= 1e-14 * scale);
        let dt = 0.01 + s * 1e-3;
        let next = model.step(&x, &u, 0.0, dt);
        assert!((next - (x + field * dt)).amax() <= 1e-14 * (scale + x.amax()));
        let step = i as usize;
        let q = p.a * x[0] * x[0] + p.c * s + x[1];
        assert!((model.running(&x, step) - q).abs() <= 1e-14 * (1.0 + q.abs()));
        assert_eq!(model.terminal(&x), p.b * x[1]);
        assert_eq!(model.terminated(&x), x[0] > 1.0);
        // A plant that says it cannot terminate is never terminated, whatever its test says.
        assert!(!PlantModel(Affine::<false>(p)).terminated(&x));
    }
    // The same in f32 (the parameters rounded once).
    let x = SVector::<f32, 2>::new(0.4, -1.2);
    let f = model.drift(&x, 0.0);
    let want = f_direct(&p, &Vector2::new(0.4f32.into(), (-1.2f32).into()));
    assert!((f64::from(f[1]) - want[1]).abs() <= 1e-6 * (1.0 + want[1].abs()));
}

#[test]
fn the_default_step_is_explicit_euler_on_the_field_in_every_precision() {
    let model = PlantModel(Affine::<false>(TestParams::default()));
    let x = SVector::<f32, 2>::new(0.3, 0.9);
    let u = SVector::<f32, 2>::new(-1.0, 0.5);
    let field = model.vector_field(&x, &u, 0.0);
    let dt = 0.05f32;
    let next = model.step(&x, &u, 0.0, dt);
    for i in 0..2 {
        assert_eq!(next[i], field[i] * dt + x[i]);
    }
}

fn check_ops<S: ModelScalar<Mask = bool> + Into<f64> + Copy>(a: S, b: S) {
    let (x, y): (f64, f64) = (a.into(), b.into());
    let close = |got: S, want: f64, tol: f64| {
        let got: f64 = got.into();
        assert!(
            (got - want).abs() <= tol * (1.0 + want.abs()) || (got.is_nan() && want.is_nan()),
            "{got} vs {want} at ({x}, {y})"
        );
    };
    close(a + b, x + y, 1e-6);
    close(a - b, x - y, 1e-6);
    close(a * b, x * y, 1e-6);
    close(-a, -x, 0.0);
    if y != 0.0 {
        close(a / b, x / y, 1e-6);
    }
    close(a.abs(), x.abs(), 0.0);
    close(a.abs().sqrt(), x.abs().sqrt(), 1e-6);
    close(a.min(b), x.min(y), 0.0);
    close(a.max(b), x.max(y), 0.0);
    close(a.atan(), x.atan(), 1e-6);
    let small = a * S::constant(0.02);
    let xs: f64 = small.into();
    close(small.tan(), xs.tan(), 1e-6);
    let k: f64 = S::constant(0.01).into();
    close((a * S::constant(0.01)).exp(), (k * x).exp(), 1e-6);
    let (s, c) = a.sincos();
    close(s, x.sin(), 1e-6);
    close(c, x.cos(), 1e-6);
    assert_eq!(a.lt(b), x < y);
    assert_eq!(a.gt(b), x > y);
    // Strict at equality.
    assert!(!a.lt(a) && !a.gt(a));
    assert!(!S::never());
    close(S::select(a.lt(b), a, b), x.min(y), 0.0);
    close(S::select(a.gt(b), a, b), x.max(y), 0.0);
    close(a.mul_add(b, S::constant(0.5)), x * y + 0.5, 1e-6);
    close(
        a.clamp_to(S::constant(-1.0), S::constant(2.0)),
        x.clamp(-1.0, 2.0),
        0.0,
    );
}

proptest! {
    #[test]
    fn every_real_is_a_model_scalar_with_its_own_operations(a in -50.0f64..50.0, b in -50.0f64..50.0) {
        check_ops::<f64>(a, b);
        check_ops::<f32>(a as f32, b as f32);
        prop_assert_eq!(<f64 as ModelScalar>::constant(0.1), 0.1);
        prop_assert_eq!(<f32 as ModelScalar>::constant(0.1), 0.1f32);
    }
}
