//! Seeded forests of cylinders for the quadrotor tasks of Sec. VI.C-D (`std`).
//!
//! The paper's forests have trees "on average 3, 4 or 5 m apart". We place one trunk per cell of
//! a square lattice of the given spacing, jittered uniformly inside its cell (a jittered grid):
//! the density is exactly one tree per `spacing^2`, like a lattice, but without straight
//! corridors. Trunks too close to the start or the goal are dropped. With a speed set, every
//! trunk moves at that speed in its own uniformly random direction (Sec. VI.D: 3 m/s), reflecting
//! off the forest's edges ([`Cylinder::position_at`]).

use rand_core::Rng;
use rand_pcg::Pcg32;

use super::obstacles::{
    Cylinder, GridError, GridLayout, Nearest, ObstacleGrid, ObstacleIndex, Rect,
};
use mppi_core::Real;

/// How to grow a forest. All lengths in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ForestConfig {
    /// Lattice spacing: the average distance between neighbouring trunks (3, 4 or 5 in the paper).
    pub spacing: f64,
    /// The forest's extent (also the reflecting walls of moving trunks).
    pub area: Rect<f64>,
    /// Smallest trunk radius.
    pub radius_min: f64,
    /// Largest trunk radius.
    pub radius_max: f64,
    /// Jitter as a fraction of the spacing, in `[0, 1]` (1: anywhere in the cell).
    pub jitter: f64,
    /// Trunk speed \[m/s\] (0: static; Sec. VI.D uses 3).
    pub speed: f64,
    /// No trunk closer than this to `start` or `goal` (horizontal distance to the surface).
    pub keep_clear: f64,
    /// Start position `(x, y, z)`.
    pub start: [f64; 3],
    /// Goal position `(x, y, z)`.
    pub goal: [f64; 3],
    /// Generator seed: the same seed gives the same forest.
    pub seed: u64,
}

impl Default for ForestConfig {
    /// A 4 m forest 40 m long and 20 m wide between a start at `(-3, 0, 2)` and a goal at
    /// `(43, 0, 2)`, trunk radii 0.25-0.5 m, static.
    fn default() -> Self {
        Self {
            spacing: 4.0,
            area: Rect {
                x_min: 0.0,
                x_max: 40.0,
                y_min: -10.0,
                y_max: 10.0,
            },
            radius_min: 0.25,
            radius_max: 0.5,
            jitter: 0.8,
            speed: 0.0,
            keep_clear: 1.5,
            start: [-3.0, 0.0, 2.0],
            goal: [43.0, 0.0, 2.0],
            seed: 1,
        }
    }
}

/// A generated forest.
#[derive(Clone, Debug, PartialEq)]
pub struct Forest {
    /// What it was grown from.
    pub config: ForestConfig,
    /// The trunks (positions at time zero).
    pub trunks: Vec<Cylinder<f64>>,
}

/// Uniform in `[0, 1)` from 53 random bits.
fn uniform(rng: &mut Pcg32) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

impl Forest {
    /// Grows the forest `config` describes (deterministic in `config.seed`).
    pub fn generate(config: ForestConfig) -> Self {
        let mut rng = Pcg32::new(config.seed, 0xda3e_39cb_94b9_5bdb);
        let a = config.area;
        let s = config.spacing.max(1e-3);
        let nx = ((a.x_max - a.x_min) / s).floor().max(0.0) as usize;
        let ny = ((a.y_max - a.y_min) / s).floor().max(0.0) as usize;
        let jitter = config.jitter.clamp(0.0, 1.0);
        let mut trunks = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let cx = a.x_min + (i as f64 + 0.5) * s;
                let cy = a.y_min + (j as f64 + 0.5) * s;
                // Draw every number for every cell, kept or not, so that changing `keep_clear`
                // or the start does not reshuffle the rest of the forest.
                let x = cx + (uniform(&mut rng) - 0.5) * jitter * s;
                let y = cy + (uniform(&mut rng) - 0.5) * jitter * s;
                let radius =
                    config.radius_min + uniform(&mut rng) * (config.radius_max - config.radius_min);
                let heading = uniform(&mut rng) * std::f64::consts::TAU;
                let clear =
                    |p: &[f64; 3]| ((x - p[0]).hypot(y - p[1]) - radius) >= config.keep_clear;
                if clear(&config.start) && clear(&config.goal) {
                    trunks.push(Cylinder {
                        x,
                        y,
                        radius,
                        vx: config.speed * heading.cos(),
                        vy: config.speed * heading.sin(),
                    });
                }
            }
        }
        Self { config, trunks }
    }

    /// The trunks in scalar type `T`.
    pub fn trunks_as<T: Real>(&self) -> Vec<Cylinder<T>> {
        self.trunks
            .iter()
            .map(|c| Cylinder {
                x: T::c(c.x),
                y: T::c(c.y),
                radius: T::c(c.radius),
                vx: T::c(c.vx),
                vy: T::c(c.vy),
            })
            .collect()
    }

    /// Whether the trunks move.
    pub fn is_moving(&self) -> bool {
        self.config.speed != 0.0
    }

    /// A spatial index over the trunks at time `t` with cells of one spacing (about one trunk
    /// per cell), covering the forest's area.
    pub fn grid<T: Real>(&self, t: T) -> Result<OwnedGrid<T>, GridError> {
        let a = self.config.area;
        let area = Rect {
            x_min: T::c(a.x_min),
            x_max: T::c(a.x_max),
            y_min: T::c(a.y_min),
            y_max: T::c(a.y_max),
        };
        let bounds = self.is_moving().then_some(area);
        OwnedGrid::new(
            self.trunks_as(),
            GridLayout::covering(&area, T::c(self.config.spacing)),
            t,
            bounds,
        )
    }
}

/// An [`ObstacleGrid`] that owns its obstacles and buckets.
#[derive(Clone, Debug, PartialEq)]
pub struct OwnedGrid<T> {
    layout: GridLayout<T>,
    obstacles: Vec<Cylinder<T>>,
    cell_start: Vec<u32>,
    items: Vec<u32>,
    built_at: T,
    bounds: Option<Rect<T>>,
    /// The obstacles' largest speed and radius: fixed with the obstacles, so found once here
    /// rather than on every query.
    extremes: (T, T),
}

impl<T: Real> OwnedGrid<T> {
    /// Buckets `obstacles` at time `t` into `layout` (see [`ObstacleGrid::build`]).
    pub fn new(
        obstacles: Vec<Cylinder<T>>,
        layout: GridLayout<T>,
        t: T,
        bounds: Option<Rect<T>>,
    ) -> Result<Self, GridError> {
        let mut cell_start = vec![0u32; layout.cells().saturating_add(1)];
        let mut items = vec![0u32; obstacles.len()];
        let extremes =
            ObstacleGrid::build(layout, &obstacles, t, bounds, &mut cell_start, &mut items)?
                .extremes();
        Ok(Self {
            layout,
            obstacles,
            cell_start,
            items,
            built_at: t,
            bounds,
            extremes,
        })
    }

    /// Re-buckets the (moving) obstacles for time `t`, reusing the buffers.
    pub fn rebuild(&mut self, t: T) -> Result<(), GridError> {
        ObstacleGrid::build(
            self.layout,
            &self.obstacles,
            t,
            self.bounds,
            &mut self.cell_start,
            &mut self.items,
        )?;
        self.built_at = t;
        Ok(())
    }

    /// The borrowed index, as the costs take it.
    pub fn view(&self) -> ObstacleGrid<'_, T> {
        ObstacleGrid::from_parts(
            self.layout,
            &self.obstacles,
            &self.cell_start,
            &self.items,
            self.built_at,
            self.bounds,
            self.extremes.0,
            self.extremes.1,
        )
    }
}

impl<T: Real> ObstacleIndex<T> for OwnedGrid<T> {
    fn nearest(&self, x: T, y: T, t: T) -> Option<Nearest<T>> {
        self.view().nearest(x, y, t)
    }
    fn for_each_within(&self, x: T, y: T, t: T, radius: T, visit: &mut dyn FnMut(usize, T)) {
        self.view().for_each_within(x, y, t, radius, visit);
    }
    fn position_of(&self, index: usize, t: T) -> Option<(T, T)> {
        self.view().position_of(index, t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_forest_and_density_matches_spacing() {
        for spacing in [3.0, 4.0, 5.0] {
            let cfg = ForestConfig {
                spacing,
                keep_clear: 0.0,
                ..ForestConfig::default()
            };
            let a = Forest::generate(cfg);
            assert_eq!(a, Forest::generate(cfg));
            let expected = ((40.0 / spacing) as usize) * ((20.0 / spacing) as usize);
            assert_eq!(a.trunks.len(), expected);
            for t in &a.trunks {
                assert!(cfg.area.contains(t.x, t.y));
                assert!(t.radius >= 0.25 && t.radius <= 0.5);
            }
        }
        let other = Forest::generate(ForestConfig {
            seed: 2,
            ..ForestConfig::default()
        });
        assert_ne!(other, Forest::generate(ForestConfig::default()));
    }

    #[test]
    fn start_and_goal_are_clear_and_trunks_move_at_the_given_speed() {
        let cfg = ForestConfig {
            speed: 3.0,
            start: [10.0, 0.0, 2.0],
            keep_clear: 2.0,
            ..ForestConfig::default()
        };
        let f = Forest::generate(cfg);
        for t in &f.trunks {
            assert!((t.x - 10.0).hypot(t.y) - t.radius >= 2.0);
            assert!((t.speed() - 3.0).abs() < 1e-12);
        }
        // The owned index answers like a scan, and rebuilding later stays exact.
        let mut grid = f.grid::<f64>(0.0).unwrap();
        for time in [0.0, 2.5] {
            grid.rebuild(time).unwrap();
            let view = grid.view();
            for (x, y) in [(5.0, 1.0), (20.0, -7.0), (50.0, 0.0)] {
                let best = f
                    .trunks
                    .iter()
                    .map(|c| {
                        let (cx, cy) = c.position_at(time + 0.7, Some(&cfg.area));
                        (x - cx).hypot(y - cy) - c.radius
                    })
                    .fold(f64::INFINITY, f64::min);
                let n = view.nearest(x, y, time + 0.7).unwrap();
                assert!((n.distance - best).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn an_owned_grid_answers_as_one_built_at_the_query_time() {
        let cfg = ForestConfig {
            speed: 3.0,
            ..ForestConfig::default()
        };
        let f = Forest::generate(cfg);
        // Bucketed at 0 and never again, as the comparisons' monitors keep it.
        let owned = f.grid::<f64>(0.0).unwrap();
        let fresh = |t: f64| {
            let (layout, bounds) = (owned.layout, owned.bounds);
            let mut cell_start = vec![0u32; layout.cells() + 1];
            let mut items = vec![0u32; f.trunks.len()];
            let grid = ObstacleGrid::build(
                layout,
                &owned.obstacles,
                t,
                bounds,
                &mut cell_start,
                &mut items,
            )
            .unwrap();
            let extremes = grid.extremes();
            let answers: Vec<f64> = [(5.0, 1.0), (20.0, -7.0), (38.0, 9.0), (60.0, 0.0)]
                .iter()
                .map(|&(x, y)| grid.nearest(x, y, t).unwrap().distance)
                .collect();
            (extremes, answers)
        };
        for t in [0.0, 0.7, 4.0, 15.0] {
            let (extremes, answers) = fresh(t);
            assert_eq!(owned.extremes, extremes);
            let mine: Vec<f64> = [(5.0, 1.0), (20.0, -7.0), (38.0, 9.0), (60.0, 0.0)]
                .iter()
                .map(|&(x, y)| ObstacleIndex::nearest(&owned, x, y, t).unwrap().distance)
                .collect();
            assert_eq!(mine, answers, "t = {t}");
        }
    }
}
