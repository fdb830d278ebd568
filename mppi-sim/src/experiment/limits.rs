//! Size limits of an experiment, each with its reason: the memory a rollout count takes against
//! what the machine has, a sampling scale every engine can represent, and caps on grids and
//! forests. The closed loop's own limits (periods, sub-steps, warm-up) are in
//! [`crate::sim`].

use crate::sim::num;

/// Bytes one rollout may take on the most demanding engine: the GPU engine keeps `N` costs and
/// `N * NU` perturbations per rollout in `f32` on the device and in its staging buffer, and
/// reads them back as `f32` and then `f64` on the host: `(4 + 4 + 4 + 8) N (1 + NU)`.
pub fn bytes_per_rollout(horizon: usize, nu: usize) -> u64 {
    20 * (horizon as u64) * (1 + nu as u64)
}

/// The memory assumed where the available memory cannot be read (`/proc/meminfo`) \[bytes\].
pub const ASSUMED_MEMORY: u64 = 8 << 30;

/// Memory available to a run \[bytes\]: `MemAvailable` of `/proc/meminfo`, else
/// [`ASSUMED_MEMORY`].
pub fn available_memory() -> u64 {
    // A few KiB on Linux; bounded like every other read.
    super::files::read_text(std::path::Path::new("/proc/meminfo"), 1 << 20)
        .ok()
        .and_then(|text| {
            let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
            let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
            kib.checked_mul(1024)
        })
        .unwrap_or(ASSUMED_MEMORY)
}

/// The core's bound on `K` (`u32`).
pub const CORE_MAX_ROLLOUTS: u64 = u32::MAX as u64;

/// The most rollouts that fit in `available` bytes (and the core's bound), at least 1.
pub fn max_rollouts(per_rollout: u64, available: u64) -> u64 {
    (available / per_rollout.max(1)).clamp(1, CORE_MAX_ROLLOUTS)
}

/// `Err(message)` if `rollouts` do not fit: the message gives the memory needed, the memory
/// available and the allowed range.
pub fn check_rollouts(
    rollouts: usize,
    horizon: usize,
    nu: usize,
    available: u64,
) -> Result<(), String> {
    let per = bytes_per_rollout(horizon, nu);
    let max = max_rollouts(per, available);
    if rollouts as u64 <= max {
        return Ok(());
    }
    let need = per.saturating_mul(rollouts as u64);
    Err(format!(
        "{rollouts} rollouts need {} ({per} bytes each: 20 N (1 + NU) with N = {horizon}, \
         NU = {nu}), more than the {} available (allowed 1..={max})",
        gb(need),
        gb(available)
    ))
}

/// Bytes in GB (10^9), one decimal.
pub fn gb(bytes: u64) -> String {
    format!("{:.1} GB", bytes as f64 / 1e9)
}

/// The largest sample magnitude allowed, `sqrt(f32::MAX)` (1.8e19): the GPU engine samples and
/// squares perturbations in `f32`, so a larger one would be infinite there.
pub const MAX_SAMPLE_SCALE: f64 = 1.844_674_3e19;

/// `Err(message)` if the largest sampled standard deviation, `max_j noise_std_j sqrt(nu / dt)`,
/// exceeds [`MAX_SAMPLE_SCALE`].
pub fn check_sample_scale(nu: f64, dt: f64, max_std: f64) -> Result<(), String> {
    let scale = max_std * (nu / dt).sqrt();
    if scale <= MAX_SAMPLE_SCALE {
        return Ok(());
    }
    Err(format!(
        "the sampled noise noise_std * sqrt(nu / dt) = {} does not fit f32 (the GPU engine's \
         type) when squared; allowed nu <= {} with these noise_std and dt",
        num(scale),
        num((MAX_SAMPLE_SCALE / max_std).powi(2) * dt)
    ))
}

/// The most points a sweep grid may have (`rollouts x nu x seeds`): a results CSV of this many
/// rows stays under [`CSV_LIMIT`](super::files::CSV_LIMIT).
pub const MAX_GRID_POINTS: usize = 100_000;

/// The most trunks a forest may have: `(width / spacing) (depth / spacing)` lattice cells (the
/// shipped forests have under 100; a million already takes seconds per rebucketing).
pub const MAX_TRUNKS: f64 = 1e6;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rollout_limit_is_memory_over_bytes_per_rollout() {
        assert_eq!(bytes_per_rollout(50, 1), 2000);
        assert_eq!(max_rollouts(2000, 20_000_000), 10_000);
        assert_eq!(max_rollouts(2000, 10), 1);
        assert_eq!(max_rollouts(1, u64::MAX), CORE_MAX_ROLLOUTS);
        assert!(check_rollouts(10_000, 50, 1, 20_000_000).is_ok());
        let err = check_rollouts(10_001, 50, 1, 20_000_000).unwrap_err();
        assert!(
            err.contains("0.0 GB") && err.contains("allowed 1..=10000"),
            "{err}"
        );
        let err = check_rollouts(1_000_000_000, 50, 1, 25_800_000_000).unwrap_err();
        assert!(
            err.starts_with("1000000000 rollouts need 2000.0 GB"),
            "{err}"
        );
        assert!(err.contains("25.8 GB available"), "{err}");
    }

    #[test]
    fn the_sample_scale_is_bounded_by_sqrt_f32_max() {
        assert!((MAX_SAMPLE_SCALE - f64::from(f32::MAX).sqrt()).abs() < 1e13);
        assert!(check_sample_scale(1000.0, 0.02, 0.01).is_ok());
        // 0.01 sqrt(nu / 0.02) = 1.8e19 at nu = 6.8e40.
        assert!(check_sample_scale(6.0e40, 0.02, 0.01).is_ok());
        let err = check_sample_scale(7.0e40, 0.02, 0.01).unwrap_err();
        assert!(err.contains("f32") && err.contains("nu <= 6.8"), "{err}");
        assert!(check_sample_scale(f64::INFINITY, 0.02, 0.01).is_err());
    }
}
