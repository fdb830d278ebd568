//! Experiments (`std`): TOML files ([`config`], [`sections`]), the four scenarios
//! ([`scenarios`]) and parameter sweeps ([`sweep`], resumed from their CSV by [`resume`] with
//! rows keyed on [`hash`], in a directory held by [`lock`], split over machines and merged back
//! by [`shard`]); file access ([`files`]) and size limits ([`limits`]).
//!
//! Every experiment file has one schema. Its top-level key says what it is: `scenario` (one
//! closed-loop run, [`config`]), `experiment` (a sweep of that scenario file over a `[grid]`,
//! [`sweep`]) or `comparison` (MPPI against MPC-DDP and the team success rates of Figs. 3-10,
//! `mppi_sim::compare::file`). The settings sit in the same sections with the same meaning in
//! each: `[controller]` (the MPPI parameters), `[sim]` (the closed loop), `[grid]` (the points
//! swept), the model's section and `[forest]`, `[ddp]` (the baseline) and `[output]` (where the
//! results go: `dir`, and the plots). `mppi-sim run <file>` runs a scenario or comparison file,
//! `mppi-sim sweep <file>` a sweep.

pub mod config;
pub mod files;
pub mod hash;
pub mod limits;
pub mod lock;
pub mod resume;
pub mod scenarios;
pub mod sections;
pub mod shard;
pub mod sweep;

pub use config::{ConfigError, Experiment, Scenario};
pub use scenarios::{Overrides, RunReport, check, run};
pub use shard::{MergeError, MergeReport, Shard, ShardError, merge};
pub use sweep::{Sweep, SweepReport, run_sweep, run_sweep_part};

/// The built-in experiment file of a named scenario (the files under `mppi-sim/experiments/`,
/// compiled in so the CLI works from any directory).
pub fn builtin(scenario: Scenario) -> (&'static str, &'static str) {
    match scenario {
        Scenario::Cartpole => (
            "experiments/cartpole.toml",
            include_str!("../../experiments/cartpole.toml"),
        ),
        Scenario::Racecar => (
            "experiments/racecar.toml",
            include_str!("../../experiments/racecar.toml"),
        ),
        Scenario::Quadrotor => (
            "experiments/quadrotor.toml",
            include_str!("../../experiments/quadrotor.toml"),
        ),
        Scenario::Team => (
            "experiments/team.toml",
            include_str!("../../experiments/team.toml"),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn builtin_files_parse_and_validate() {
        for s in [
            Scenario::Cartpole,
            Scenario::Racecar,
            Scenario::Quadrotor,
            Scenario::Team,
        ] {
            let (name, text) = builtin(s);
            let e = Experiment::parse(text, Path::new(name)).unwrap();
            assert_eq!(e.scenario, s);
        }
    }

    #[test]
    fn every_shipped_experiment_file_parses() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                if text.contains("[grid]") {
                    Sweep::load(&path).unwrap();
                } else {
                    Experiment::parse(&text, &path).unwrap();
                }
            }
        }
    }
}
