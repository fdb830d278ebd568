//! Plants written once for the engine agreement tests (GPU and SIMD CPU).

#![allow(dead_code)]

use mppi_core::plant::{ModelScalar, NoEnvironment, Of, Plant, PlantCost, PlantParams};

mppi_core::parameters! {
    /// A made-up sled's constants.
    pub struct SledParams / SledParamsOf {
        /// Thrust limit.
        pub u_max = 1.5,
        /// Speed limit.
        pub v_max = 0.6,
        /// Quadratic drag.
        pub drag = 0.3,
        /// Strength of the `atan` restoring force.
        pub spring = 0.8,
        /// Thrust gain when moving backwards.
        pub reverse_gain = 0.5,
        /// The crash bound on `|x0|` at the initial state.
        pub crash = 1.0,
        /// How much the crash bound narrows per step taken (a crash test that moves in time).
        pub crash_narrowing = 0.003,
        /// Where the `exp` bump of the cost sits.
        pub goal = 0.7,
        /// Terminal weight.
        pub w_terminal = 3.0,
    }
}

/// A 2-state sled, `x = (position, velocity)`, with thrust saturation, a speed limit, a
/// direction-dependent gain, a `tan` in the cost and a crash (frozen) beyond
/// `|x0| > crash - steps * crash_narrowing`: every `ModelScalar` op, and a crash test that
/// depends on the steps taken.
#[derive(Clone, Copy, Debug, Default)]
pub struct Sled(pub SledParams);

impl PlantParams for Sled {
    type Params = SledParams;
    type Env = NoEnvironment;
    const NAME: &'static str = "sled";
    fn params(&self) -> &SledParams {
        &self.0
    }
    fn env(&self) -> &NoEnvironment {
        &NoEnvironment
    }
}

impl PlantCost<2> for Sled {
    const CAN_TERMINATE: bool = true;
    fn running<S: ModelScalar>(p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 2], step: S) -> S {
        let r = (x[0] * x[0] + x[1] * x[1] + S::constant(0.01)).sqrt();
        let d = x[0] - p.goal;
        let bump = (-(d * d) * S::constant(4.0)).exp();
        r - bump + S::constant(0.01) * step + S::constant(0.05) * (S::constant(0.5) * x[0]).tan()
    }
    fn terminal<S: ModelScalar>(p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 2]) -> S {
        p.w_terminal * x[0].abs()
    }
    fn terminated<S: ModelScalar>(
        p: &Of<Self, S>,
        _env: &NoEnvironment,
        x: &[S; 2],
        steps: S,
    ) -> S::Mask {
        let bound = p.crash - steps * p.crash_narrowing;
        (x[0].gt(bound) | x[0].lt(-bound)) & !S::never()
    }
}

impl Plant<2, 1> for Sled {
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 2], u: &[S; 1], _t: S) -> [S; 2] {
        let thrust = u[0].clamp_to(-p.u_max, p.u_max);
        let gain = S::select(x[1].lt(S::constant(0.0)), p.reverse_gain, S::constant(1.0));
        let a = gain * thrust - p.drag * x[1] * x[1].abs() - p.spring * x[0].atan();
        let v = x[1].min(p.v_max).max(-p.v_max);
        [v, a]
    }
}
