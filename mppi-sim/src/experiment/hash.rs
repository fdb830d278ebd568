//! A stable identity for a fully resolved experiment, recorded in each sweep row: FNV-1a
//! (64-bit) over a canonical text, the experiment re-serialized to TOML.
//!
//! The canonical text is `mppi-sim experiment v1`, the engine asked for, then every section of
//! the experiment after the sweep's overrides, in field order, defaults filled in. The output
//! settings (`[output]`) and the engine-error policy are left out: they do not change a result.
//! `std`'s `DefaultHasher` is not used because its output may change between Rust versions;
//! FNV-1a and `toml`'s float formatting (shortest round-trip) do not.

use super::config::Experiment;
use crate::engine::EngineKind;

/// FNV-1a, 64-bit: offset basis `0xcbf29ce484222325`, prime `0x100000001b3`.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The canonical text of `exp` run on `engine`.
pub fn canonical(exp: &Experiment, engine: EngineKind) -> String {
    // Serializing plain data to TOML cannot fail; should it, the Debug form still identifies the
    // experiment (and is stable for a given build).
    let body = toml::to_string(exp).unwrap_or_else(|e| format!("{exp:?} ({e})"));
    format!(
        "# mppi-sim experiment v1\nengine = \"{}\"\n{body}",
        engine.name()
    )
}

/// The experiment hash: 16 lower-case hex digits of [`fnv1a64`] of [`canonical`].
pub fn experiment_hash(exp: &Experiment, engine: EngineKind) -> String {
    format!("{:016x}", fnv1a64(canonical(exp, engine).as_bytes()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn fnv1a_matches_the_published_test_vectors() {
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    const BASE: &str = "scenario = \"cartpole\"\n[controller]\nrollouts = 4\nnu = 10.0\n\
                        lambda = 1e-4\nnoise_std = [0.01]\n[sim]\nduration = 0.1\n";

    fn hash(text: &str) -> String {
        let e = Experiment::parse(text, Path::new("a.toml")).unwrap();
        experiment_hash(&e, EngineKind::Cpu)
    }

    #[test]
    fn the_hash_follows_what_changes_a_result_and_nothing_else() {
        let h = hash(BASE);
        assert_eq!(h.len(), 16);
        // Layout, comments, explicit defaults and the output section do not matter.
        let same = format!("# note\n{}\n[output]\nplots = false\ndir = \"x\"\n", BASE)
            .replace("[sim]", "[sim]\nsubsteps = 10");
        assert_eq!(hash(&same), h);
        let e = Experiment::parse(BASE, Path::new("b/other.toml")).unwrap();
        assert_eq!(experiment_hash(&e, EngineKind::Cpu), h);
        assert_ne!(experiment_hash(&e, EngineKind::Reference), h);
        for (from, to) in [
            ("duration = 0.1", "duration = 0.2"),
            ("noise_std = [0.01]", "noise_std = [0.02]"),
            ("nu = 10.0", "nu = 10.000001"),
            ("rollouts = 4", "rollouts = 5"),
            ("[sim]", "[sim]\nnoise_seed = 1"),
            ("[sim]", "[cartpole]\npole_length = 0.3\n[sim]"),
        ] {
            assert_ne!(hash(&BASE.replace(from, to)), h, "{to}");
        }
    }
}
