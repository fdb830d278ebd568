//! Tests of the parent module.
use super::*;
use crate::cpu::lanes::{Fused, Unfused};
use mppi_core::nalgebra::SVector;
use mppi_core::plant::NoEnvironment;
use mppi_core::{Cost, Dynamics};

mppi_core::parameters! {
    /// A damped sled's constants (test).
    pub struct SledParams / SledParamsOf {
        /// Damping \[1/s\].
        pub damping = 0.3,
        /// Weight on the speed.
        pub w = 0.5,
        /// The wall: a rollout past it ends \[m\].
        pub wall = 1.5,
    }
}

// A ramp `3 x - y` to look up: the sled's cost on the block path.
use crate::cpu::block::tests::Sum as Ramp;

/// The sled's height term, without and with a lookup.
trait Height: Environment + Sized {
    fn height<S: ModelScalar>(&self, x: S, v: S) -> S;
}
impl Height for NoEnvironment {
    fn height<S: ModelScalar>(&self, x: S, v: S) -> S {
        S::constant(0.5) * x - v
    }
}
impl Height for Ramp {
    fn height<S: ModelScalar>(&self, x: S, v: S) -> S {
        S::query(self, [x, v])
    }
}

/// A sled on a line: every cost term depends on the state, the step, and (with `Ramp`) a
/// lookup, and it ends past the wall.
struct Sled<E>(SledParams, E);
impl<E: Height> PlantParams for Sled<E> {
    type Params = SledParams;
    type Env = E;
    const NAME: &'static str = "sled";
    fn params(&self) -> &SledParams {
        &self.0
    }
    fn env(&self) -> &E {
        &self.1
    }
}
impl<E: Height> PlantCost<2> for Sled<E> {
    const CAN_TERMINATE: bool = true;
    fn running<S: ModelScalar>(p: &Of<Self, S>, env: &E, x: &[S; 2], step: S) -> S {
        x[0] * x[0] + p.w * x[1] * x[1] + S::constant(0.01) * step + env.height(x[0], x[1])
    }
    fn terminal<S: ModelScalar>(_p: &Of<Self, S>, env: &E, x: &[S; 2]) -> S {
        S::constant(10.0) * x[0].abs() - env.height(x[1], x[0])
    }
    fn terminated<S: ModelScalar>(p: &Of<Self, S>, _env: &E, x: &[S; 2], steps: S) -> S::Mask {
        (x[0] + S::constant(0.1) * steps).gt(p.wall)
    }
}
impl<E: Height> Plant<2, 1> for Sled<E> {
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 2], u: &[S; 1], _t: S) -> [S; 2] {
        [x[1], u[0] - p.damping * x[1]]
    }
}

/// Every `BatchModel` method of `PlantModel` on 8 lanes against the scalar `PlantModel`
/// (`Dynamics` + `Cost` on `f32`), lane by lane, on the lane path (no lookup) and on the
/// block path (a lookup).
fn check_batch_model<E: Height + Sync>(env: E) {
    const L: usize = 8;
    let model = PlantModel(Sled(SledParams::default(), env));
    let xs: [[f32; 2]; L] = core::array::from_fn(|l| {
        let f = l as f32;
        [f * 0.35 - 0.9, 1.1 - 0.25 * f]
    });
    let us: [f32; L] = core::array::from_fn(|l| (l as f32 * 0.7).sin());
    let (mut x, mut v) = ([[0.0f32; L]; 2], [[0.0f32; L]; 1]);
    for l in 0..L {
        (x[0][l], x[1][l], v[0][l]) = (xs[l][0], xs[l][1], us[l]);
    }
    let (step, t, dt) = (3usize, 0.2f32, 0.05f32);
    let close = |a: f32, b: f32, what: &str| {
        assert!(
            (a - b).abs() <= 1e-6 * (1.0 + b.abs()),
            "{what}: {a} vs {b}"
        );
    };
    let batch = |m: &PlantModel<Sled<E>>| {
        let q = BatchModel::<2, 1, L>::running::<Unfused>(m, &x, step);
        let phi = BatchModel::<2, 1, L>::terminal::<Unfused>(m, &x);
        let done = BatchModel::<2, 1, L>::terminated::<Unfused>(m, &x);
        let (q2, done2) = BatchModel::<2, 1, L>::running_and_terminated::<Unfused>(m, &x, step);
        let mut stepped = x;
        BatchModel::<2, 1, L>::step::<Unfused>(m, &mut stepped, &v, t, dt);
        let mut both = x;
        let q3 = BatchModel::<2, 1, L>::running_then_step::<Unfused>(m, &mut both, &v, step, t, dt);
        (q, phi, done, q2, done2, stepped, q3, both)
    };
    let (q, phi, done, q2, done2, stepped, q3, both) = batch(&model);
    let mut ended = 0;
    for l in 0..L {
        let xl = SVector::<f32, 2>::new(xs[l][0], xs[l][1]);
        let ul = SVector::<f32, 1>::new(us[l]);
        let want_q = Cost::<f32, 2>::running(&model, &xl, step);
        close(q[l], want_q, "running");
        close(q2[l], want_q, "running_and_terminated");
        close(q3[l], want_q, "running_then_step");
        close(phi[l], Cost::<f32, 2>::terminal(&model, &xl), "terminal");
        assert_eq!(
            done[l],
            Cost::<f32, 2>::terminated(&model, &xl),
            "terminated, lane {l}"
        );
        assert_eq!(
            done2[l],
            model.terminated_at(&xl, step),
            "terminated_at, lane {l}"
        );
        let next = Dynamics::<f32, 2, 1>::step(&model, &xl, &ul, t, dt);
        for i in 0..2 {
            close(stepped[i][l], next[i], "step");
            close(both[i][l], next[i], "running_then_step's step");
        }
        // Every lane moves (its speed is not 0), so a step that does nothing shows.
        assert!(next[0] != xl[0], "lane {l} does not move");
        ended += usize::from(done2[l]);
    }
    // Some lanes end and some do not, so neither constant answer passes.
    assert!(ended > 0 && ended < L, "{ended} of {L} lanes ended");
    assert!(done.iter().any(|d| *d) && !done.iter().all(|d| *d));
}

#[test]
fn the_batch_model_of_a_plant_is_the_scalar_plant_lane_by_lane() {
    check_batch_model(NoEnvironment);
    check_batch_model(Ramp);
}

fn check_atan<A: Arith>() {
    let mut worst = 0.0f64;
    for i in -4000..=4000 {
        let x = i as f32 * 0.01 + (i as f32).powi(3) * 1e-7;
        let got = f64::from(atan::<A>(x));
        worst = worst.max((got - f64::from(x).atan()).abs());
    }
    for x in [
        0.0f32,
        -0.0,
        1e-30,
        1e30,
        -1e30,
        f32::INFINITY,
        f32::NEG_INFINITY,
    ] {
        let got = f64::from(atan::<A>(x));
        worst = worst.max((got - f64::from(x).atan()).abs());
    }
    assert!(worst < 2e-7, "atan error {worst}");
    // atan(+0) is +0, not -0.
    assert_eq!(atan::<A>(0.0).to_bits(), 0.0f32.to_bits());
}

#[test]
fn atan_is_within_2e_7_of_f64() {
    check_atan::<Fused>();
    check_atan::<Unfused>();
}

#[test]
fn lane_operations_are_the_f32_operations() {
    type X = Lane<Unfused>;
    let values = [-2.0f32, -0.5, 0.25, 3.0, 0.0, 1e-3];
    for &a in &values {
        for &b in &values {
            let (x, y) = (X::new(a), X::new(b));
            assert_eq!((x + y).0, a + b);
            assert_eq!((x - y).0, a - b);
            assert_eq!((x * y).0, a * b);
            if b != 0.0 {
                assert_eq!((x / y).0, a / b);
            }
            assert_eq!(x.min(y).0, a.min(b));
            assert_eq!(x.max(y).0, a.max(b));
            assert_eq!(x.lt(y), a < b);
            assert_eq!(x.gt(y), a > b);
            assert_eq!(X::select(x.lt(y), x, y).0, a.min(b));
            assert_eq!(x.mul_add(y, X::new(1.0)).0, a * b + 1.0);
            assert_eq!(
                Lane::<Fused>::new(a)
                    .mul_add(Lane::new(b), Lane::new(1.0))
                    .0,
                a.mul_add(b, 1.0)
            );
        }
        let x = X::new(a);
        assert_eq!((-x).0, -a);
        assert_eq!(x.abs().0, a.abs());
        assert_eq!(x.abs().sqrt().0, a.abs().sqrt());
        assert_eq!(x.clamp_to(X::new(-1.0), X::new(1.0)).0, a.clamp(-1.0, 1.0));
        let (s, c) = x.sincos();
        assert!((s.0 - a.sin()).abs() < 2e-7);
        assert!((c.0 - a.cos()).abs() < 2e-7);
        assert!((x.exp().0 / a.exp() - 1.0).abs() < 3e-7);
        let t = f64::from(x.tan().0);
        let want = f64::from(a).tan();
        assert!(
            (t - want).abs() <= 1e-6 * (1.0 + want.abs()),
            "tan({a}): {t} vs {want}"
        );
    }
    assert!(!X::never());
    // On equal values `min` and `max` keep `self`, as the block's do: the sign of a zero
    // shows which.
    for (a, b) in [(0.0f32, -0.0f32), (-0.0, 0.0)] {
        assert_eq!(X::new(a).min(X::new(b)).0.to_bits(), a.to_bits());
        assert_eq!(X::new(a).max(X::new(b)).0.to_bits(), a.to_bits());
    }
}
