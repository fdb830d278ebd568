//! The model written once (`mppi_core::plant`): the scalar trait on `f32`/`f64` against the
//! direct operations, the parameter struct's order, and `PlantModel`'s `Dynamics` and `Cost`
//! against the plant's functions written out by hand.

use mppi_core::nalgebra::{SMatrix, SVector, Vector2};
use mppi_core::plant::{
    Environment, ModelScalar, NoEnvironment, Of, Parameters, Plant, PlantCost, PlantModel,
    PlantParams, Query,
};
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

/// An environment with two queries: `slope a0 + a1^2` and `a0 - slope` (both in `f32`).
#[derive(Clone, Copy, Debug)]
struct Ramp {
    slope: f32,
}

impl Environment for Ramp {
    const WGSL: &'static str = "fn ramp(a: f32, b: f32) -> f32 { return grid[0] * a + b * b; }";
    fn grid(&self, push: &mut dyn FnMut(f32)) {
        push(self.slope);
    }
}

impl Query<2> for Ramp {
    const WGSL_NAME: &'static str = "ramp";
    fn query(&self, [a, b]: [f32; 2]) -> f32 {
        self.slope * a + b * b
    }
}

impl Query<1> for Ramp {
    const WGSL_NAME: &'static str = "ramp_one";
    fn query(&self, [a]: [f32; 1]) -> f32 {
        a - self.slope
    }
}

/// `x = (x0, x1)`, two controls: `f = (x1, -a sin x0 + b x0 x1)`,
/// `G = [[0, c], [c, x0]]`, so both columns and both rows of `G` matter. The cost reads the
/// [`Ramp`] at `(x0, x1)` and the terminal cost at `x1`.
#[derive(Clone, Copy, Debug)]
struct Affine<const CRASH: bool>(TestParams, Ramp);

impl<const CRASH: bool> Default for Affine<CRASH> {
    fn default() -> Self {
        Self(TestParams::default(), Ramp { slope: 0.5 })
    }
}

impl<const CRASH: bool> PlantParams for Affine<CRASH> {
    type Params = TestParams;
    type Env = Ramp;
    const NAME: &'static str = "affine";
    fn params(&self) -> &TestParams {
        &self.0
    }
    fn env(&self) -> &Ramp {
        &self.1
    }
}

impl<const CRASH: bool> PlantCost<2> for Affine<CRASH> {
    const CAN_TERMINATE: bool = CRASH;
    fn running<S: ModelScalar>(p: &Of<Self, S>, env: &Ramp, x: &[S; 2], step: S) -> S {
        p.a * x[0] * x[0] + p.c * step + x[1] + S::query(env, [x[0], x[1]])
    }
    fn terminal<S: ModelScalar>(p: &Of<Self, S>, env: &Ramp, x: &[S; 2]) -> S {
        p.b * x[1] * S::query(env, [x[1]])
    }
    /// Holds for `x0 > 1` or after more than 40 steps (and, were it asked, regardless of
    /// `CAN_TERMINATE`).
    fn terminated<S: ModelScalar>(_p: &Of<Self, S>, _env: &Ramp, x: &[S; 2], steps: S) -> S::Mask {
        x[0].gt(S::constant(1.0)) | steps.gt(S::constant(40.5))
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
    let ramp = Ramp { slope: -1.25 };
    let model = PlantModel(Affine::<true>(p, ramp));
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
        // The query runs in f32 on the arguments rounded once.
        let (x0, x1) = (x[0] as f32, x[1] as f32);
        let looked_up = f64::from(-1.25 * x0 + x1 * x1);
        let q = p.a * x[0] * x[0] + p.c * s + x[1] + looked_up;
        assert!((model.running(&x, step) - q).abs() <= 1e-14 * (1.0 + q.abs()));
        assert_eq!(model.terminal(&x), p.b * x[1] * f64::from(x1 + 1.25));
        assert_eq!(model.terminated(&x), x[0] > 1.0);
        // After step `step`, `step + 1` steps have been taken.
        assert_eq!(model.terminated_at(&x, step), x[0] > 1.0 || step + 1 > 40);
        // A plant that says it cannot terminate is never terminated, whatever its test says.
        assert!(!PlantModel(Affine::<false>(p, ramp)).terminated(&x));
    }
    // The same in f32 (the parameters rounded once).
    let x = SVector::<f32, 2>::new(0.4, -1.2);
    let f = model.drift(&x, 0.0);
    let want = f_direct(&p, &Vector2::new(0.4f32.into(), (-1.2f32).into()));
    assert!((f64::from(f[1]) - want[1]).abs() <= 1e-6 * (1.0 + want[1].abs()));
}

/// A block of queries is the queries point by point, and the combined cost and crash test is
/// the two asked separately, the crash after one more step.
#[test]
fn the_block_query_and_the_combined_cost_are_their_parts() {
    let ramp = Ramp { slope: -0.75 };
    let args = [
        [0.5f32, -1.0, 2.25, 3.0, -0.125],
        [1.5, 0.0, -2.0, 0.25, 4.0],
    ];
    let got = Query::<2>::query_block(&ramp, &args);
    for l in 0..5 {
        assert_eq!(got[l], Query::<2>::query(&ramp, [args[0][l], args[1][l]]));
    }
    assert_eq!(
        Query::<1>::query_block(&ramp, &[[1.0f32, 2.0]]),
        [1.75, 2.75]
    );
    let p = TestParams::default().lift(|_, v| v);
    let x = [0.25f64, -0.5];
    for step in [0.0, 39.0, 40.0, 41.0] {
        let (q, done) = <Affine<true> as PlantCost<2>>::running_and_terminated(&p, &ramp, &x, step);
        assert_eq!(
            q,
            <Affine<true> as PlantCost<2>>::running(&p, &ramp, &x, step)
        );
        // The crash test holds after more than 40 steps: from step 40 on.
        assert_eq!(done, step >= 40.0, "step {step}");
    }
}

#[test]
fn the_default_step_is_explicit_euler_on_the_field_in_every_precision() {
    let model = PlantModel(Affine::<false>::default());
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

#[test]
fn a_query_gets_its_arguments_unchanged_in_f32_and_rounded_once_in_f64() {
    let ramp = Ramp { slope: 3.0 };
    // f32: exactly the f32 computation.
    let (a, b) = (0.1f32, -0.7f32);
    assert_eq!(f32::query(&ramp, [a, b]), 3.0 * a + b * b);
    assert_eq!(f32::query(&ramp, [a]), a - 3.0);
    // f64: the arguments rounded to f32, the value widened exactly.
    let (a, b) = (0.1f64, 1.0f64 + 1e-12);
    let want = 3.0 * (a as f32) + (b as f32) * (b as f32);
    assert_eq!(f64::query(&ramp, [a, b]), f64::from(want));
    assert_ne!(f64::query(&ramp, [a, b]), 3.0 * a + b * b);
    // The environment's data is what its WGSL reads.
    let mut grid = Vec::new();
    ramp.grid(&mut |v| grid.push(v));
    assert_eq!(grid, [3.0]);
    let mut none = Vec::new();
    NoEnvironment.grid(&mut |v| none.push(v));
    assert!(none.is_empty() && NoEnvironment::WGSL.is_empty());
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
