//! Figs. 9-10: teams of 3 and 9 quadrotors through a forest with static trunks and with trunks
//! moving at 3 m/s (Sec. VI.D). MPPI only: the paper compares no DDP here.
//!
//! The team is one system ([`Team`](crate::models::team::Team), 48 or 144 states) with the coupled
//! [`TeamForestCost`](crate::costs::team::TeamForestCost);
//! each vehicle flies to its own formation slot beyond the forest. A run succeeds when every
//! vehicle passes the far edge with no crash (trunk, ground or another vehicle) within the time
//! limit. The success rate over seeded runs (forest seed = noise seed) is reported with its
//! Wilson 95% interval, against the number of rollouts.

use std::fmt::Write as _;
use std::path::Path;

use super::controller::ControllerSettings;
use super::stats::wilson;
use super::team_runs::{RUNS_FILE, RunRow, runs_csv};
use super::{CompareError, draw, write_file};
use crate::experiment::Shard;
use crate::experiment::hash::fnv1a64;
use crate::plot::chart::color;
use crate::plot::{Chart, Mark, Series};

mod flight;
#[cfg(test)]
mod tests;

use flight::fly_team_of_size;
pub use flight::{TeamFlight, fly_team};

/// Planning horizon: 50 steps = 1 s at 50 Hz.
pub const TEAM_N: usize = 50;

/// The team experiment's settings (`fig9-10.toml`), each with its key in the comparison file
/// ([`crate::compare::file`]).
#[derive(Clone, Debug, PartialEq)]
pub struct TeamExperiment {
    /// `comparison`: the comparison (`fig9-10`).
    pub kind: String,
    /// `grid.teams`: team sizes to run (3 and/or 9).
    pub teams: Vec<usize>,
    /// `grid.rollouts`: rollout counts.
    pub rollouts: Vec<usize>,
    /// `grid.speeds`: trunk speeds \[m/s\] (0: static; the paper: 3).
    pub speeds: Vec<f64>,
    /// `grid.seeds`: seeded runs per point.
    pub seeds: u64,
    /// `forest.spacing`: average trunk spacing \[m\].
    pub spacing: f64,
    /// `forest.length`: forest length along `x` \[m\].
    pub length: f64,
    /// `sim.duration`: time limit per run \[s\].
    pub time_limit: f64,
    /// `controller.dt`: control period \[s\].
    pub dt: f64,
    /// `sim.substeps`: RK4 substeps of the plant.
    pub plant_substeps: usize,
    /// `controller.nu`: exploration factor.
    pub nu: f64,
    /// `controller.lambda`: temperature.
    pub lambda: f64,
    /// `controller.noise_std`: natural rotor-command noise \[rpm sqrt(s)\].
    pub sigma_rpm: f64,
    /// `controller.rpm_max`: largest rotor command \[rpm\].
    pub rpm_max: f64,
    /// `controller.collective`: the collective part of each vehicle's rotor noise: `Sigma_v =
    /// sigma^2 (I + c 1 1^T)` for its four rotors (0: independent rotors, the paper's); vehicles
    /// stay independent.
    pub collective: f64,
    /// `output.paths`: whether to write every flight's paths (`fig9-10_paths.csv`: each vehicle's
    /// position at each tick); they change no result, so the settings hash leaves them out.
    pub paths: bool,
    /// MPPI's settings beyond the paper's (absent: the paper's; [`ControllerSettings`]).
    pub controller: ControllerSettings,
}

impl Default for TeamExperiment {
    fn default() -> Self {
        Self {
            kind: "fig9-10".into(),
            teams: vec![3, 9],
            rollouts: vec![100, 300, 1000],
            speeds: vec![0.0, 3.0],
            seeds: 4,
            spacing: 5.0,
            length: 30.0,
            time_limit: 15.0,
            dt: 0.02,
            plant_substeps: 4,
            nu: 1.0,
            lambda: 0.1,
            sigma_rpm: 20.0,
            rpm_max: 6000.0,
            collective: 0.0,
            paths: false,
            controller: ControllerSettings::default(),
        }
    }
}

/// One flight of the Figs. 9-10 grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlightKey {
    /// Vehicles in the team.
    pub team: usize,
    /// Trunk speed \[m/s\].
    pub speed: f64,
    /// Rollouts `K`.
    pub rollouts: usize,
    /// Forest and noise seed.
    pub seed: u64,
}

impl core::fmt::Display for FlightKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "team = {}, speed = {}, K = {}, seed = {}",
            self.team, self.speed, self.rollouts, self.seed
        )
    }
}

impl TeamExperiment {
    /// Every flight of the grid in the order it is flown: team, then trunk speed, then `K`,
    /// then seed. Flight `j` is shard `j % n + 1`'s ([`team_runs`](super::team_runs)).
    pub fn flights(&self) -> Vec<FlightKey> {
        let mut v = Vec::new();
        for &team in &self.teams {
            for &speed in &self.speeds {
                for &rollouts in &self.rollouts {
                    for seed in 0..self.seeds {
                        v.push(FlightKey {
                            team,
                            speed,
                            rollouts,
                            seed,
                        });
                    }
                }
            }
        }
        v
    }

    /// The flight whose paths Fig. 9 draws: the largest team at the largest `K` in the first
    /// static forest (none when the grid has no static forest).
    pub fn shown_flight(&self) -> Option<FlightKey> {
        let key = FlightKey {
            team: self.teams.iter().copied().max()?,
            speed: 0.0,
            rollouts: self.rollouts.iter().copied().max()?,
            seed: 0,
        };
        (self.speeds.contains(&0.0) && self.seeds > 0).then_some(key)
    }

    /// 16 hex digits of FNV-1a over the settings a flight's result depends on: every field but
    /// the grid (`teams`, `rollouts`, `speeds`, `seeds`), the controller and its engine included.
    pub fn settings_hash(&self) -> String {
        let settings = Self {
            teams: Vec::new(),
            rollouts: Vec::new(),
            speeds: Vec::new(),
            seeds: 0,
            paths: false,
            ..self.clone()
        };
        let text = format!("mppi-sim fig9-10 v1 {settings:?}");
        format!("{:016x}", fnv1a64(text.as_bytes()))
    }
}

/// Figs. 9-10: success rate against rollouts for each team size and trunk speed. Writes
/// `fig9-10_runs.csv`, `fig10_summary.csv`, `fig10.png`/`.svg` and `fig9.png`/`.svg` (the largest
/// team's paths in the first static forest at the largest `K`).
pub fn fig9_10(exp: &TeamExperiment, out: &Path) -> Result<String, CompareError> {
    fig9_10_part(exp, out, None)
}

/// [`fig9_10`], or with `shard` only that shard's flights: their `fig9-10_runs.csv`, and Fig. 9
/// when its flight is the shard's; the summary and Fig. 10 come from
/// [`merge`](super::team_runs::merge). Returns the summary CSV, or for a shard a line saying
/// what it flew.
pub fn fig9_10_part(
    exp: &TeamExperiment,
    out: &Path,
    shard: Option<Shard>,
) -> Result<String, CompareError> {
    let hash = exp.settings_hash();
    let shown = exp.shown_flight();
    let flights = exp.flights();
    let mut rows = Vec::new();
    let mut paths = String::from(PATHS_HEADER);
    for (j, &key) in flights.iter().enumerate() {
        if shard.is_some_and(|s| !s.owns(j)) {
            continue;
        }
        let f = fly_team_of_size(exp, key.team, key.rollouts, key.speed, key.seed)?;
        rows.push(RunRow {
            key,
            success: f.success,
            time: f.time,
            end: f.reason.to_string(),
            vehicle: f.vehicle,
            min_altitude: f.min_altitude,
            hash: hash.clone(),
        });
        if exp.paths {
            push_paths(&mut paths, &key, &f, exp.dt);
        }
        if Some(key) == shown {
            draw_fig9(exp, &key, &f, out)?;
        }
    }
    write_file(&out.join(RUNS_FILE), &runs_csv(&rows))?;
    if exp.paths {
        write_file(&out.join(PATHS_FILE), &paths)?;
    }
    match shard {
        None => summarize(exp, &rows, out),
        Some(s) => Ok(format!(
            "shard {s}: {} of the grid's {} flights into {}\n",
            rows.len(),
            flights.len(),
            out.display()
        )),
    }
}

/// The paths file's name, written when [`TeamExperiment::paths`] is set.
pub const PATHS_FILE: &str = "fig9-10_paths.csv";
const PATHS_HEADER: &str = "team,speed,rollouts,seed,vehicle,t,x,y,z\n";

/// Appends flight `k`'s paths, one row per vehicle and tick (tick `i` at `t = i dt`).
fn push_paths(s: &mut String, k: &FlightKey, f: &TeamFlight, dt: f64) {
    for (v, path) in f.paths.iter().enumerate() {
        for (i, p) in path.iter().enumerate() {
            let t = i as f64 * dt;
            let _ = writeln!(
                s,
                "{},{},{},{},{v},{t},{},{},{}",
                k.team, k.speed, k.rollouts, k.seed, p.x, p.y, p.z
            );
        }
    }
}

/// The ways a flight ends short of `through`, counted in the summary's columns.
const ENDS: [&str; 5] = ["trunk", "ground", "collision", "timed_out", "diverged"];

/// Writes `fig10_summary.csv` and Fig. 10 from `rows`, for every point of the grid whose seeds
/// are all there; returns the summary CSV.
pub fn summarize(
    exp: &TeamExperiment,
    rows: &[RunRow],
    out: &Path,
) -> Result<String, CompareError> {
    let mut summary = format!(
        "team,speed,rollouts,n,successes,rate,low95,high95,{}\n",
        ENDS.join(",")
    );
    let mut plot = Chart {
        title: "Fig. 10: team success rate".into(),
        xlabel: "rollouts K".into(),
        ylabel: "success rate".into(),
        log_x: true,
        y_range: Some((-0.05, 1.05)),
        ..Chart::default()
    };
    for (mi, &m) in exp.teams.iter().enumerate() {
        for (si, &speed) in exp.speeds.iter().enumerate() {
            let mut pts = Vec::new();
            for &k in &exp.rollouts {
                let point: Vec<&RunRow> = rows
                    .iter()
                    .filter(|r| r.key.team == m && r.key.speed == speed && r.key.rollouts == k)
                    .collect();
                let n = exp.seeds as usize;
                if point.len() != n {
                    continue;
                }
                let ok = point.iter().filter(|r| r.success).count();
                let (lo, hi) = wilson(ok, n);
                let rate = ok as f64 / n.max(1) as f64;
                let ends = ENDS.map(|e| point.iter().filter(|r| r.end == e).count().to_string());
                let _ = writeln!(
                    summary,
                    "{m},{speed},{k},{n},{ok},{rate},{lo},{hi},{}",
                    ends.join(",")
                );
                // Error bar: the wider side of the Wilson interval.
                pts.push((k as f64, rate, (hi - rate).max(rate - lo)));
            }
            plot.series.push(Series {
                name: format!("{m} quads, {speed} m/s"),
                color: color(2 * mi + si),
                points: pts,
                mark: Mark::Points,
            });
        }
    }
    write_file(&out.join("fig10_summary.csv"), &summary)?;
    draw(&plot, &out.join("fig10"))?;
    Ok(summary)
}

/// Fig. 9: the paths of flight `key` among the trunks of its forest at time 0.
fn draw_fig9(
    exp: &TeamExperiment,
    key: &FlightKey,
    f: &TeamFlight,
    out: &Path,
) -> Result<(), CompareError> {
    let forest = exp.forest(key.speed, key.seed + 1);
    let p9 = Chart {
        title: format!(
            "Fig. 9: {} quadrotors, K = {} ({})",
            key.team,
            key.rollouts,
            if f.success { "success" } else { "failure" }
        ),
        xlabel: "x [m]".into(),
        ylabel: "y [m]".into(),
        equal_aspect: true,
        circles: forest.trunks.iter().map(|c| (c.x, c.y, c.radius)).collect(),
        series: f
            .paths
            .iter()
            .enumerate()
            .map(|(i, p)| Series {
                name: format!("quad {i}"),
                color: color(i),
                points: p.iter().map(|q| (q.x, q.y, 0.0)).collect(),
                mark: Mark::Line,
            })
            .collect(),
        ..Chart::default()
    };
    draw(&p9, &out.join("fig9"))
}
