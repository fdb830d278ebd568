//! The swing-up scenario shared by the firmware binaries, the board examples and the host: model,
//! parameters, plant and the pass criterion.

use mppi_core::nalgebra::SVector;
use mppi_core::{Dynamics, MppiParams, Weighting};

/// The model the scenario simulates (controller, plant and host): `mppi-sim`'s no_std Sec. VI.A
/// cart-pole, whose sin/cos are `f32`-only in `f32` (`mppi_core::Real::fast_sin_cos`).
pub type Model = mppi_sim::models::cartpole::CartPoleVelocity<f32>;
/// The swing-up cost of the scenario (Sec. VI.A).
pub type SwingUp = mppi_sim::costs::cartpole::CartPoleCost<f32>;

/// The scenario's model.
pub fn model() -> Model {
    Model::default()
}

/// The model's identity for the configuration hash ([`mppi_core::link::config_hash`]): its
/// implementation and the constants of model and cost, so that a host simulating another model
/// (or other constants) is refused.
pub fn model_id() -> u64 {
    let (m, c) = (model(), cost());
    mppi_core::link::Fnv64::new()
        .bytes(b"mppi-sim cartpole-velocity, fast_sin_cos")
        .f32(m.gravity)
        .f32(m.pole_length)
        .f32(m.velocity_gain)
        .bytes(b"swing-up cost, Sec. VI.A")
        .f32(c.position)
        .f32(c.angle)
        .f32(c.velocity)
        .f32(c.angular_velocity)
        .finish()
}

/// The scenario's cost.
pub fn cost() -> SwingUp {
    SwingUp::default()
}

/// Horizon `N` (1 s at 50 Hz, Sec. VI.A).
pub const HORIZON: usize = 50;
/// Control period (s): 50 Hz.
pub const DT: f32 = 0.02;
/// Temperature: `lambda = R / rho = 1e-4` (Sec. VI.A: `R = 1`, `1/sqrt(rho) = 0.01`).
pub const LAMBDA: f32 = 1e-4;
/// Natural control noise standard deviation `1/sqrt(rho)`.
pub const SIGMA: f32 = 0.01;
/// Exploration factor `nu` (the paper varies it between 1 and 1500).
pub const NU_EXPLORE: f32 = 100.0;
/// The desired-velocity bound (m/s).
pub const U_MAX: f32 = 10.0;
/// Plant integration sub-steps per control period.
pub const PLANT_SUBSTEPS: usize = 4;

/// The controller type of every scenario.
pub type CartPoleMppi = mppi_core::Mppi<f32, 4, 1, HORIZON>;

/// The scenario's parameters for `rollouts` rollouts and `seed`, with total-cost weighting (the
/// one an offload link can carry, and the cheapest on a microcontroller).
pub fn params(rollouts: usize, seed: u64) -> MppiParams<f32, 1> {
    let mut p = MppiParams::<f32, 1>::isotropic(LAMBDA, NU_EXPLORE, DT, rollouts, SIGMA);
    p.u_min = SVector::<f32, 1>::new(-U_MAX);
    p.u_max = SVector::<f32, 1>::new(U_MAX);
    p.weighting = Weighting::Total;
    p.seed = seed;
    p
}

/// The start state: at rest, hanging down.
pub fn start() -> SVector<f32, 4> {
    SVector::<f32, 4>::zeros()
}

/// Advances the simulated plant by one control period under `u` (finer Euler sub-steps than the
/// controller's model, so the plant is not exactly the model).
pub fn plant_step(x: &SVector<f32, 4>, u: f32, t: f32) -> SVector<f32, 4> {
    let h = DT / PLANT_SUBSTEPS as f32;
    let u = SVector::<f32, 1>::new(u);
    let mut x = *x;
    for _ in 0..PLANT_SUBSTEPS {
        x = model().step(&x, &u, t, h);
    }
    x
}

/// How far the pole is from upright, in `[0, pi]` (`theta = 0` hangs down).
pub fn angle_from_upright(theta: f32) -> f32 {
    let two_pi = 2.0 * core::f32::consts::PI;
    let d = libm::fmodf(theta - core::f32::consts::PI, two_pi);
    let d = if d < 0.0 { d + two_pi } else { d };
    if d > core::f32::consts::PI {
        two_pi - d
    } else {
        d
    }
}

/// Tracks the swing-up: since when the pole has stayed within [`UP_TOL`] of upright.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SwingUpMonitor {
    /// The step since which the pole has stayed upright (`None`: not upright now).
    pub upright_since: Option<u32>,
    /// Steps recorded so far.
    pub steps: u32,
    /// The first step at which the pole had been up for [`HOLD_STEPS`] (the swing-up time).
    pub swung_up_at: Option<u32>,
}

/// The angle from upright (rad) that counts as "up".
pub const UP_TOL: f32 = 0.5;
/// How long (steps) the pole must stay up for a pass: 2 s.
pub const HOLD_STEPS: u32 = 100;

impl SwingUpMonitor {
    /// Records the state after a step.
    pub fn record(&mut self, x: &SVector<f32, 4>) {
        let up = angle_from_upright(x[1]) < UP_TOL;
        self.upright_since = match (up, self.upright_since) {
            (true, None) => Some(self.steps),
            (true, s) => s,
            (false, _) => None,
        };
        self.steps += 1;
        if self.swung_up_at.is_none() && self.held() >= HOLD_STEPS {
            self.swung_up_at = self.upright_since;
        }
    }

    /// How long the pole has been up now (steps).
    pub fn held(&self) -> u32 {
        self.upright_since.map_or(0, |s| self.steps - s)
    }

    /// Whether the pole is up now and has been held for [`HOLD_STEPS`].
    pub fn passed(&self) -> bool {
        self.held() >= HOLD_STEPS
    }
}
