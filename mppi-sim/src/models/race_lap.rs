//! The race car of Sec. VI.B on its elliptical track, written once for every engine: the
//! bicycle model with Fiala tires of [`RaceCar`](super::racecar::RaceCar) and the track cost of
//! [`RaceTrackCost`](crate::costs::racecar::RaceTrackCost), as a [`Plant`], and the one place
//! their constants live ([`RaceLapParams`]).
//!
//! `RaceCar<T>` and `RaceTrackCost<T>` (the MPC-DDP baseline's and the comparisons' types) take
//! their defaults from here and evaluate these functions, so the scalar engines, MPC-DDP's dual
//! numbers, the SIMD lanes and the GPU's generated WGSL all run this one source. The branches of
//! the tire model (friction limit, full slide, the drive-force derating) are selects.

use mppi_core::plant::{ModelScalar, NoEnvironment, Of, Plant, PlantCost, PlantParams};

use super::GRAVITY;

mppi_core::parameters! {
    /// The race car's and the track's constants (Appendix D; the defaults are a 1:5-scale rally
    /// car, see [`RaceCar`](super::racecar::RaceCar)'s `Default`) and the steering limit.
    #[cfg_attr(feature = "std", derive(serde::Deserialize, serde::Serialize))]
    #[cfg_attr(feature = "std", serde(deny_unknown_fields, default))]
    pub struct RaceLapParams / RaceLapParamsOf {
        /// Vehicle mass `M` \[kg\].
        pub mass = 21.7,
        /// Yaw moment of inertia `I_z` \[kg m^2\].
        pub yaw_inertia = 1.1,
        /// Centre of mass to the front axle `a` \[m\].
        pub front_axle = 0.3,
        /// Centre of mass to the rear axle `b` \[m\].
        pub rear_axle = 0.3,
        /// Cornering stiffness `C` of each lumped axle \[N/rad\] (Appendix D: 1200).
        pub cornering_stiffness = 1200.0,
        /// Tire-road friction coefficient `mu` (Appendix D: 0.55).
        pub friction = 0.55,
        /// Steering lag gain `k_delta` \[1/s\] (Appendix D: 10).
        pub steer_gain = 10.0,
        /// Drive-force lag gain `k_F` \[1/s\] (Appendix D: 10).
        pub force_gain = 10.0,
        /// Floor on `v_x` in the slip-angle denominators \[m/s\].
        pub min_speed = 0.5,
        /// Gravitational acceleration \[m/s^2\].
        pub gravity = GRAVITY,
        /// The track's semi-axis along `x` \[m\] (13).
        pub semi_axis_x = 13.0,
        /// The track's semi-axis along `y` \[m\] (6).
        pub semi_axis_y = 6.0,
        /// Weight on the squared track error `d^2` (100).
        pub w_track = 100.0,
        /// Desired forward speed \[m/s\] (7).
        pub target_speed = 7.0,
        /// Weight on `(v_x - target)^2` (1).
        pub w_speed = 1.0,
        /// The steering command's bound \[rad\] (the controller's clamp; the dynamics do not
        /// read it).
        pub steer_limit = 0.6,
    }
}

/// Fiala brush-model lateral force of one lumped axle (Hindiyeh 2013, Eq. 2.5-2.7) \[N\]; see
/// [`fiala_lateral_force`](super::racecar::fiala_lateral_force) for the formula. Branch-free:
/// zero for a non-positive friction limit, the full-slide force beyond the slide slip.
#[inline(always)]
pub fn fiala<S: ModelScalar>(alpha: S, c: S, friction: S, normal_load: S, derating: S) -> S {
    let zero = S::constant(0.0);
    let f_max = derating * friction * normal_load;
    let t = alpha.tan();
    let t_slide = S::constant(3.0) * f_max / c;
    let adhesion = -c * t + c * c / (S::constant(3.0) * f_max) * t.abs() * t
        - c * c * c / (S::constant(27.0) * f_max * f_max) * t * t * t;
    let slide = S::select(alpha.gt(zero), -f_max, f_max);
    let force = S::select(t.abs().lt(t_slide), adhesion, slide);
    S::select(f_max.gt(zero), force, zero)
}

/// The front and rear slip angles `(alpha_F, alpha_R)` \[rad\] at `x`.
#[inline(always)]
pub fn slip_angles<S: ModelScalar>(p: &RaceLapParamsOf<S>, x: &[S; 8]) -> (S, S) {
    let (v_x, v_y, r, delta) = (x[3], x[4], x[5], x[6]);
    let v = v_x.max(p.min_speed);
    let beta = v_y / v;
    let alpha_f = (beta + p.front_axle * r / v).atan() - delta;
    let alpha_r = (beta - p.rear_axle * r / v).atan();
    (alpha_f, alpha_r)
}

/// The static normal loads `(F_zF, F_zR) = M g (b, a) / (a + b)` \[N\].
#[inline(always)]
pub fn axle_loads<S: ModelScalar>(p: &RaceLapParamsOf<S>) -> (S, S) {
    let wheelbase = p.front_axle + p.rear_axle;
    (
        p.mass * p.gravity * p.rear_axle / wheelbase,
        p.mass * p.gravity * p.front_axle / wheelbase,
    )
}

/// `(F_yF, F_yR, F_x)`: the lateral tire forces and the transmitted drive force at `x`.
#[inline(always)]
pub fn tire_forces<S: ModelScalar>(p: &RaceLapParamsOf<S>, x: &[S; 8]) -> (S, S, S) {
    let (alpha_f, alpha_r) = slip_angles(p, x);
    let (fz_f, fz_r) = axle_loads(p);
    let mu = p.friction;
    let limit = mu * fz_r;
    let f_x = x[7].max(-limit).min(limit);
    // Share of the rear friction circle left for lateral force; floored so the Fiala
    // coefficients stay finite at full drive force.
    let zero = S::constant(0.0);
    let ratio = S::select(limit.gt(zero), f_x / limit, zero);
    let xi = (S::constant(1.0) - ratio * ratio)
        .max(S::constant(1e-4))
        .sqrt();
    let c = p.cornering_stiffness;
    let f_yf = fiala(alpha_f, c, mu, fz_f, S::constant(1.0));
    let f_yr = fiala(alpha_r, c, mu, fz_r, xi);
    (f_yf, f_yr, f_x)
}

/// The drift `f(x)` of the bicycle model (Appendix D as corrected in
/// [`racecar`](super::racecar)'s module docs); `G u` adds `k_delta u_0` and `k_F u_1` to the
/// two lag states.
#[inline(always)]
pub fn drift<S: ModelScalar>(p: &RaceLapParamsOf<S>, x: &[S; 8]) -> [S; 8] {
    let (psi, v_x, v_y, r, delta, f_x_state) = (x[2], x[3], x[4], x[5], x[6], x[7]);
    let (f_yf, f_yr, f_x) = tire_forces(p, x);
    let (sin_psi, cos_psi) = psi.sincos();
    let (sin_d, cos_d) = delta.sincos();
    let m = p.mass;
    [
        v_x * cos_psi - v_y * sin_psi,
        v_x * sin_psi + v_y * cos_psi,
        r,
        (f_x - f_yf * sin_d) / m + r * v_y,
        (f_yf * cos_d + f_yr) / m - r * v_x,
        (p.front_axle * f_yf * cos_d - p.rear_axle * f_yr) / p.yaw_inertia,
        -p.steer_gain * delta,
        -p.force_gain * f_x_state,
    ]
}

/// The track cost `q = w_track d^2 + w_speed (v_x - target)^2`,
/// `d = |(x / a)^2 + (y / b)^2 - 1|` (Sec. VI.B).
#[inline(always)]
pub fn track_cost<S: ModelScalar>(p: &RaceLapParamsOf<S>, x: &[S; 8]) -> S {
    let d = track_error(p, x[0], x[1]);
    let e = x[3] - p.target_speed;
    p.w_track * d * d + p.w_speed * e * e
}

/// The track error `d = |(x / a)^2 + (y / b)^2 - 1|` (algebraic, dimensionless).
#[inline(always)]
pub fn track_error<S: ModelScalar>(p: &RaceLapParamsOf<S>, x: S, y: S) -> S {
    let (u, v) = (x / p.semi_axis_x, y / p.semi_axis_y);
    (u * u + v * v - S::constant(1.0)).abs()
}

/// The race car on the elliptical track.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RaceCarLap(pub RaceLapParams);

impl PlantParams for RaceCarLap {
    type Params = RaceLapParams;
    type Env = NoEnvironment;
    const NAME: &'static str = "racecar";
    fn params(&self) -> &RaceLapParams {
        &self.0
    }
    fn env(&self) -> &NoEnvironment {
        &NoEnvironment
    }
}

impl PlantCost<8> for RaceCarLap {
    #[inline(always)]
    fn running<S: ModelScalar>(p: &Of<Self, S>, _env: &NoEnvironment, x: &[S; 8], _step: S) -> S {
        track_cost(p, x)
    }
}

impl Plant<8, 2> for RaceCarLap {
    /// The steering angle and the drive force are directly actuated.
    const ACTUATED_START: usize = 6;

    #[inline(always)]
    fn vector_field<S: ModelScalar>(p: &Of<Self, S>, x: &[S; 8], u: &[S; 2], _t: S) -> [S; 8] {
        let mut f = drift(p, x);
        f[6] = f[6] + p.steer_gain * u[0];
        f[7] = f[7] + p.force_gain * u[1];
        f
    }
}
