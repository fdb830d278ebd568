//! Parameter validation fed arbitrary fields (the temperature modes and the control-rate weight
//! included). Asserts: no panic; `Ok` means every derived quantity is finite, the weights'
//! temperature usable, the ESS target in `[1, K]`, and the bounds contain `u_init`; `Err`
//! displays without panicking.
#![no_main]

use arbitrary::Arbitrary;
use libfuzzer_sys::fuzz_target;
use mppi_core::params::lambda_from_control_weight;
use mppi_core::update::{EssTarget, Temperature};
use mppi_core::{MppiParams, Weighting};
use nalgebra::{SMatrix, SVector};

#[derive(Arbitrary, Debug)]
struct Input {
    lambda: f32,
    nu: f32,
    dt: f32,
    rollouts: usize,
    horizon: usize,
    cov: [f32; 4],
    u_min: [f32; 2],
    u_max: [f32; 2],
    u_init: [f32; 2],
    total: bool,
    seed: u64,
    // Appended, so the earlier corpus still decodes (missing bytes read as zeros).
    temperature_mode: u8,
    temperature: f32,
    control_rate_weight: f32,
    noise_correlation: f32,
}

struct Sink(usize);
impl core::fmt::Write for Sink {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        self.0 += s.len();
        Ok(())
    }
}

fuzz_target!(|i: Input| {
    let p = MppiParams::<f32, 2> {
        lambda: i.lambda,
        nu: i.nu,
        dt: i.dt,
        rollouts: i.rollouts,
        noise_cov: SMatrix::<f32, 2, 2>::from_row_slice(&i.cov),
        u_min: SVector::from(i.u_min),
        u_max: SVector::from(i.u_max),
        u_init: SVector::from(i.u_init),
        weighting: if i.total { Weighting::Total } else { Weighting::CostToGo },
        temperature: match i.temperature_mode % 4 {
            0 => Temperature::Coupled,
            1 => Temperature::Fixed(i.temperature),
            2 => Temperature::Adaptive(EssTarget::Fraction(i.temperature)),
            _ => Temperature::Adaptive(EssTarget::Count(i.temperature)),
        },
        control_rate_weight: i.control_rate_weight,
        noise_correlation: i.noise_correlation,
        seed: i.seed,
    };
    match p.validate(i.horizon) {
        Ok(cfg) => {
            assert!(cfg.params().lambda > 0.0 && cfg.params().nu > 0.0 && cfg.params().dt > 0.0);
            assert!(cfg.rollouts() >= 1 && cfg.horizon() >= 1);
            for m in [cfg.noise_chol(), cfg.noise_cov_inv(), cfg.control_weight()] {
                assert!(m.iter().all(|v| v.is_finite()));
            }
            assert!(cfg.sample_scale().is_finite() && cfg.exploration_coeff().is_finite());
            let tau = cfg.weight_temperature();
            assert!(tau.is_finite() && tau > 0.0 && (1.0 / tau).is_finite());
            if let Some(n) = cfg.ess_target() {
                assert!(n >= 1.0 && n <= cfg.rollouts() as f32, "ESS target {n}");
            }
            let rate = cfg.rate_coeff();
            assert!(rate.is_finite() && rate >= 0.0, "rate coefficient {rate}");
            let ou = cfg.colored().ou();
            assert!(ou.a() >= 0.0 && ou.a() < 1.0 && ou.b() > 0.0 && ou.b() <= 1.0);
            let u = cfg.clamp(&p.u_init);
            assert_eq!(u, p.u_init, "u_init must already be inside the bounds");
        }
        Err(e) => {
            let mut s = Sink(0);
            core::fmt::write(&mut s, format_args!("{e}")).unwrap();
            assert!(s.0 > 0);
        }
    }
    let r = SMatrix::<f32, 2, 2>::from_row_slice(&i.cov);
    if let Ok(l) = lambda_from_control_weight(&r, &r) {
        assert!(l.is_finite() && l > 0.0);
    }
});
