//! The sections of an experiment file that describe the platform and its surroundings:
//! `[forest]`, `[team]`, `[cartpole]`, `[racecar]` and `[output]`, each with the ranges its
//! values must lie in ([`Experiment::check_sections`]).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::config::{ConfigError, Experiment};
use super::limits::MAX_TRUNKS;
use crate::env::forest::ForestConfig;
use crate::env::obstacles::Rect;

/// `[forest]`: the quadrotor scenarios' environment ([`ForestConfig`]).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ForestToml {
    /// Average trunk spacing \[m\] (3, 4 or 5).
    #[serde(default = "default_spacing")]
    pub spacing: f64,
    /// Forest extent `[x_min, x_max, y_min, y_max]` \[m\].
    #[serde(default = "default_area")]
    pub area: [f64; 4],
    /// Trunk radius range `[min, max]` \[m\].
    #[serde(default = "default_radius")]
    pub radius: [f64; 2],
    /// Trunk speed \[m/s\] (0: static; Sec. VI.D: 3).
    #[serde(default)]
    pub speed: f64,
    /// Jitter of each trunk inside its lattice cell, as a fraction of the spacing.
    #[serde(default = "default_jitter")]
    pub jitter: f64,
    /// No trunk closer than this to the start or the goal \[m\].
    #[serde(default = "default_keep_clear")]
    pub keep_clear: f64,
    /// Forest seed.
    #[serde(default = "default_forest_seed")]
    pub seed: u64,
    /// Start `(x, y, z)` \[m\].
    #[serde(default = "default_start")]
    pub start: [f64; 3],
    /// Goal `(x, y, z)` \[m\].
    #[serde(default = "default_goal")]
    pub goal: [f64; 3],
    /// Distance within which the goal counts as reached \[m\] (the task also counts as done
    /// once the vehicle is past the forest's far edge, `area[1]`).
    #[serde(default = "default_goal_radius")]
    pub goal_radius: f64,
    /// Waypoint distance \[m\]: with `carrot > 0` the cost's desired position is the point this
    /// far ahead of the vehicle towards the goal (moved every replan), not the goal itself.
    /// 0 (default): the goal.
    #[serde(default)]
    pub carrot: f64,
}

fn default_spacing() -> f64 {
    4.0
}
fn default_area() -> [f64; 4] {
    [0.0, 40.0, -10.0, 10.0]
}
fn default_radius() -> [f64; 2] {
    [0.25, 0.5]
}
fn default_jitter() -> f64 {
    ForestConfig::default().jitter
}
fn default_keep_clear() -> f64 {
    ForestConfig::default().keep_clear
}
fn default_forest_seed() -> u64 {
    1
}
fn default_start() -> [f64; 3] {
    [-3.0, 0.0, 2.0]
}
fn default_goal() -> [f64; 3] {
    [43.0, 0.0, 2.0]
}
fn default_goal_radius() -> f64 {
    1.0
}

impl Default for ForestToml {
    fn default() -> Self {
        Self {
            spacing: default_spacing(),
            area: default_area(),
            radius: default_radius(),
            speed: 0.0,
            jitter: default_jitter(),
            keep_clear: default_keep_clear(),
            seed: default_forest_seed(),
            start: default_start(),
            goal: default_goal(),
            goal_radius: default_goal_radius(),
            carrot: 0.0,
        }
    }
}

impl ForestToml {
    /// The generator settings.
    pub fn forest_config(&self) -> ForestConfig {
        let [x_min, x_max, y_min, y_max] = self.area;
        ForestConfig {
            spacing: self.spacing,
            area: Rect {
                x_min,
                x_max,
                y_min,
                y_max,
            },
            radius_min: self.radius[0],
            radius_max: self.radius[1],
            jitter: self.jitter,
            speed: self.speed,
            keep_clear: self.keep_clear,
            start: self.start,
            goal: self.goal,
            seed: self.seed,
        }
    }
}

/// `[team]`: the team scenario.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TeamToml {
    /// Number of vehicles: 3 or 9.
    #[serde(default = "default_vehicles")]
    pub vehicles: usize,
    /// Distance between neighbouring vehicles in the start and goal formations \[m\].
    #[serde(default = "default_formation")]
    pub formation_spacing: f64,
}

fn default_vehicles() -> usize {
    3
}
fn default_formation() -> f64 {
    1.5
}

impl Default for TeamToml {
    fn default() -> Self {
        Self {
            vehicles: default_vehicles(),
            formation_spacing: default_formation(),
        }
    }
}

/// `[output]`.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct OutputToml {
    /// Directory for the summary, CSV and plots (the CLI's `--out` overrides it).
    #[serde(default = "default_out")]
    pub dir: PathBuf,
    /// Draw plots.
    #[serde(default = "default_true")]
    pub plots: bool,
}

fn default_out() -> PathBuf {
    PathBuf::from("out")
}
fn default_true() -> bool {
    true
}

impl Default for OutputToml {
    fn default() -> Self {
        Self {
            dir: default_out(),
            plots: true,
        }
    }
}

/// How a value must lie.
#[derive(Clone, Copy)]
enum Range {
    /// Finite and `> 0`.
    Positive,
    /// Finite and `>= 0`.
    NonNegative,
    /// Finite.
    Finite,
}

impl Range {
    fn holds(self, v: f64) -> bool {
        match self {
            Self::Positive => v.is_finite() && v > 0.0,
            Self::NonNegative => v.is_finite() && v >= 0.0,
            Self::Finite => v.is_finite(),
        }
    }

    fn text(self) -> &'static str {
        match self {
            Self::Positive => "must be positive and finite",
            Self::NonNegative => "must be finite and at least 0",
            Self::Finite => "must be finite",
        }
    }
}

impl Experiment {
    fn in_range(&self, section: &str, fields: &[(&str, &[f64], Range)]) -> Result<(), ConfigError> {
        for (key, values, range) in fields {
            if let Some(v) = values.iter().find(|v| !range.holds(**v)) {
                return Err(self.error(section, key, format!("{v}: {}", range.text())));
            }
        }
        Ok(())
    }

    /// Checks the platform sections: every model parameter and forest value finite and in its
    /// range, the radius range ordered, the forest's area ordered and its lattice at most
    /// [`MAX_TRUNKS`] cells.
    pub fn check_sections(&self) -> Result<(), ConfigError> {
        use Range::{Finite, NonNegative, Positive};
        let c = &self.cartpole;
        self.in_range(
            "cartpole",
            &[
                ("pole_length", &[c.pole_length], Positive),
                ("velocity_gain", &[c.velocity_gain], Positive),
                ("gravity", &[c.gravity], Positive),
                ("w_position", &[c.w_position], NonNegative),
                ("w_angle", &[c.w_angle], NonNegative),
                ("w_velocity", &[c.w_velocity], NonNegative),
                ("w_angular_velocity", &[c.w_angular_velocity], NonNegative),
                ("w_terminal", &[c.w_terminal], NonNegative),
            ],
        )?;
        let r = &self.racecar;
        self.in_range(
            "racecar",
            &[
                ("mass", &[r.mass], Positive),
                ("yaw_inertia", &[r.yaw_inertia], Positive),
                ("front_axle", &[r.front_axle], Positive),
                ("rear_axle", &[r.rear_axle], Positive),
                ("cornering_stiffness", &[r.cornering_stiffness], Positive),
                ("friction", &[r.friction], Positive),
                ("min_speed", &[r.min_speed], Positive),
                ("steer_limit", &[r.steer_limit], Positive),
                ("steer_gain", &[r.steer_gain], Positive),
                ("force_gain", &[r.force_gain], Positive),
                ("gravity", &[r.gravity], Positive),
                ("semi_axis_x", &[r.semi_axis_x], Positive),
                ("semi_axis_y", &[r.semi_axis_y], Positive),
                ("w_track", &[r.w_track], NonNegative),
                ("target_speed", &[r.target_speed], Finite),
                ("w_speed", &[r.w_speed], NonNegative),
            ],
        )?;
        let f = &self.forest;
        self.in_range(
            "forest",
            &[
                ("spacing", &[f.spacing], Positive),
                ("area", &f.area, Finite),
                ("radius", &f.radius, NonNegative),
                ("speed", &[f.speed], NonNegative),
                ("jitter", &[f.jitter], NonNegative),
                ("keep_clear", &[f.keep_clear], NonNegative),
                ("start", &f.start, Finite),
                ("goal", &f.goal, Finite),
                ("goal_radius", &[f.goal_radius], Positive),
                ("carrot", &[f.carrot], NonNegative),
            ],
        )?;
        self.in_range(
            "team",
            &[(
                "formation_spacing",
                &[self.team.formation_spacing],
                NonNegative,
            )],
        )?;
        let [x0, x1, y0, y1] = f.area;
        if !(x0 < x1 && y0 < y1) {
            return Err(self.error("forest", "area", "needs x_min < x_max and y_min < y_max"));
        }
        if f.radius[0] > f.radius[1] {
            return Err(self.error("forest", "radius", "needs min <= max"));
        }
        let cells = ((x1 - x0) / f.spacing).floor() * ((y1 - y0) / f.spacing).floor();
        if cells.is_nan() || cells > MAX_TRUNKS {
            return Err(self.error(
                "forest",
                "spacing",
                format!(
                    "{} m over the area gives {cells:e} trunks; allowed at most {MAX_TRUNKS:e} \
                     (spacing >= {:.3e} m for this area)",
                    f.spacing,
                    ((x1 - x0) * (y1 - y0) / MAX_TRUNKS).sqrt()
                ),
            ));
        }
        Ok(())
    }
}
