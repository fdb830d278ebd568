//! The configuration hash a request carries, so that a sampler whose configuration differs
//! from the controller's (e.g. after a runtime `set_nu`) refuses instead of answering with costs
//! of another problem.

use crate::{Config, Weighting};

/// FNV-1a, 64 bits: a fingerprint against mistakes, not against an attacker (the MAC is).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fnv64(u64);

impl Default for Fnv64 {
    fn default() -> Self {
        Self::new()
    }
}

impl Fnv64 {
    const PRIME: u64 = 0x0000_0100_0000_01B3;

    /// The empty hash.
    pub const fn new() -> Self {
        Self(0xCBF2_9CE4_8422_2325)
    }

    /// Adds bytes.
    #[must_use]
    pub fn bytes(mut self, bytes: &[u8]) -> Self {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(Self::PRIME);
        }
        self
    }

    /// Adds a `u64`, little-endian.
    #[must_use]
    pub fn u64(self, v: u64) -> Self {
        self.bytes(&v.to_le_bytes())
    }

    /// Adds an `f32` by its bits (`0.0` and `-0.0` differ, as they would on the wire).
    #[must_use]
    pub fn f32(self, v: f32) -> Self {
        self.bytes(&v.to_bits().to_le_bytes())
    }

    /// The hash.
    pub fn finish(self) -> u64 {
        self.0
    }
}

/// The hash of everything the sampler must agree on with the controller: `lambda`, `nu`, `dt`,
/// `Sigma_u`, the bounds and `u_init`, the weighting, the horizon `N`, `K`, and `model` (the
/// caller's hash of the model's identity and parameters, e.g. built with [`Fnv64`]). The seed is
/// not in it: every request carries its own.
pub fn config_hash<const NU: usize>(config: &Config<f32, NU>, model: u64) -> u64 {
    let p = config.params();
    let mut h = Fnv64::new()
        .f32(p.lambda)
        .f32(p.nu)
        .f32(p.dt)
        .u64(config.horizon() as u64)
        .u64(u64::from(config.rollouts()))
        .u64(match p.weighting {
            Weighting::CostToGo => 0,
            Weighting::Total => 1,
        })
        .u64(NU as u64);
    for v in p
        .noise_cov
        .iter()
        .chain(p.u_min.iter())
        .chain(p.u_max.iter())
        .chain(p.u_init.iter())
    {
        h = h.f32(*v);
    }
    h.u64(model).finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MppiParams;

    #[test]
    fn every_shared_parameter_changes_the_hash() {
        let base = MppiParams::<f32, 1>::isotropic(0.5, 10.0, 0.02, 64, 0.1);
        let h = |p: MppiParams<f32, 1>, n: usize, model: u64| {
            config_hash(&p.validate(n).unwrap(), model)
        };
        let h0 = h(base, 20, 7);
        assert_eq!(h0, h(base, 20, 7));
        let mut seeded = base;
        seeded.seed = 99;
        assert_eq!(h0, h(seeded, 20, 7), "the seed travels on its own");
        let variants: [fn(&mut MppiParams<f32, 1>); 8] = [
            |p| p.lambda = 0.6,
            |p| p.nu = 11.0,
            |p| p.dt = 0.01,
            |p| p.rollouts = 65,
            |p| p.noise_cov[0] = 0.02,
            |p| p.u_max[0] = 1.0,
            |p| p.u_min[0] = -1.0,
            |p| p.weighting = Weighting::Total,
        ];
        for (i, change) in variants.iter().enumerate() {
            let mut p = base;
            change(&mut p);
            assert_ne!(h(p, 20, 7), h0, "variant {i}");
        }
        assert_ne!(h(base, 21, 7), h0, "horizon");
        assert_ne!(h(base, 20, 8), h0, "model");
        let mut c = base.validate(20).unwrap();
        c.set_nu(12.0).unwrap();
        assert_ne!(config_hash(&c, 7), h0, "a runtime set_nu");
    }
}
