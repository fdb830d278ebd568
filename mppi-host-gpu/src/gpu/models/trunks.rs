//! The forest's nearest-trunk query as an [`Environment`]: an [`ObstacleField`] bucketed into
//! the flat words `obstacles.wgsl` reads, and the same ring search written once in Rust over
//! those words and once in WGSL beside it. Every engine of a plant that looks the trunks up
//! (the reference and SIMD CPU engines through the Rust, the GPU through the WGSL) reads one
//! bucket grid the same way.

use mppi_core::plant::{Environment, Query};

use super::ObstacleField;
use super::obstacles::fold;

/// Words of the grid header (see `obstacles.wgsl`).
const HEADER: usize = 16;
/// Words per cylinder after the buckets: `(x, y, radius, vx, vy)`.
const WORDS: usize = 5;
/// Up to this many trunks a block of queries scans them all across the lanes (vectorised)
/// instead of searching the rings lane by lane.
const SCAN_MAX: usize = 64;

/// An [`ObstacleField`] bucketed for queries: the `grid` words of `obstacles.wgsl`, which the
/// Rust [`clearance`](IndexedField::clearance) reads as the WGSL `obstacle_clearance` does.
#[derive(Clone, Debug, PartialEq)]
pub struct IndexedField {
    words: Vec<f32>,
    /// The radius all trunks share, if they do: a scan then takes the smallest squared
    /// distance and one square root, which is the same minimum (`sqrt` and the subtraction of
    /// one radius are monotone, so they keep the order and the value).
    shared_radius: Option<f32>,
}

/// Why an [`ObstacleField`] cannot be indexed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FieldError {
    /// The cell side is not finite and positive, or a side has no cells.
    Geometry,
    /// `velocities` is neither empty nor one per cylinder.
    Velocities {
        /// Cylinders.
        cylinders: usize,
        /// Velocities given.
        velocities: usize,
    },
    /// A centre, radius, velocity, bound or the time is not finite.
    NotFinite,
}

impl core::fmt::Display for FieldError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Geometry => write!(
                f,
                "obstacle field: cell must be finite and > 0, with at least one cell each way"
            ),
            Self::Velocities {
                cylinders,
                velocities,
            } => write!(
                f,
                "obstacle field: {velocities} velocities for {cylinders} cylinders (0 or one each)"
            ),
            Self::NotFinite => write!(f, "obstacle field: a value is not finite"),
        }
    }
}

impl std::error::Error for FieldError {}

impl IndexedField {
    /// Buckets `field` at its [`time`](ObstacleField::time).
    pub fn new(field: &ObstacleField) -> Result<Self, FieldError> {
        let finite = field.origin.iter().all(|v| v.is_finite())
            && field.time.is_finite()
            && field.cylinders.iter().flatten().all(|v| v.is_finite())
            && field.velocities.iter().flatten().all(|v| v.is_finite())
            && field.bounds.iter().flatten().all(|v| v.is_finite());
        if !finite {
            return Err(FieldError::NotFinite);
        }
        if !field.velocities.is_empty() && field.velocities.len() != field.cylinders.len() {
            return Err(FieldError::Velocities {
                cylinders: field.cylinders.len(),
                velocities: field.velocities.len(),
            });
        }
        let words = field.to_grid().ok_or(FieldError::Geometry)?;
        let shared_radius = field.cylinders.first().map(|c| c[2]).filter(|r| {
            field
                .cylinders
                .iter()
                .all(|c| c[2].to_bits() == r.to_bits())
        });
        Ok(Self {
            words,
            shared_radius,
        })
    }

    /// No trunks: the clearance is 1e6 m everywhere.
    pub fn empty() -> Self {
        let words = ObstacleField::empty().to_grid().unwrap_or_default();
        Self {
            words,
            shared_radius: None,
        }
    }

    /// The words the WGSL reads.
    pub fn words(&self) -> &[f32] {
        &self.words
    }

    /// The time the buckets hold the centres at \[s\].
    pub fn time(&self) -> f32 {
        self.word(8)
    }

    #[inline(always)]
    fn word(&self, i: usize) -> f32 {
        self.words.get(i).copied().unwrap_or(0.0)
    }

    #[inline(always)]
    fn bits(&self, i: usize) -> u32 {
        self.word(i).to_bits()
    }

    /// Cylinder `k`'s centre `elapsed` seconds after the field's time (`obstacle_centre`).
    #[inline(always)]
    fn centre(&self, ob: usize, k: usize, elapsed: f32) -> (f32, f32) {
        let base = ob + WORDS * k;
        let (px, py) = (self.word(base), self.word(base + 1));
        let (vx, vy) = (self.word(base + 3), self.word(base + 4));
        if vx == 0.0 && vy == 0.0 {
            return (px, py);
        }
        let (qx, qy) = (px + vx * elapsed, py + vy * elapsed);
        if self.bits(9) == 0 {
            return (qx, qy);
        }
        (
            fold(qx, self.word(10), self.word(11)),
            fold(qy, self.word(12), self.word(13)),
        )
    }

    /// Distance from `(x, y)` to the nearest trunk surface `elapsed` seconds after the field's
    /// time (negative inside; 1e6 without trunks). A small forest (at most 64 trunks) is
    /// scanned, a larger one searched ring by ring ([`ring_search`](Self::ring_search), the
    /// WGSL's `obstacle_clearance`): both give the exact minimum over the trunks.
    #[inline(always)]
    pub fn clearance(&self, x: f32, y: f32, elapsed: f32) -> f32 {
        let count = self.bits(5) as usize;
        if count == 0 {
            return 1e6;
        }
        if count <= SCAN_MAX {
            // The block scan of one point: the same code, so the same values as a block's.
            let [d] = self.scan_block(&[[x], [y], [elapsed]], count);
            return d;
        }
        self.ring_search(x, y, elapsed)
    }

    /// The ring search of `obstacle_clearance`, stopped once no unvisited ring can hold a
    /// closer surface (1e6 without trunks).
    pub fn ring_search(&self, x: f32, y: f32, elapsed: f32) -> f32 {
        let count = self.bits(5) as usize;
        if count == 0 {
            return 1e6;
        }
        let cell = self.word(2);
        let (nx, ny) = (self.bits(3), self.bits(4));
        // How far any centre can be from where it was bucketed, plus the largest radius.
        let slack = self.word(7) * elapsed.abs() + self.word(6);
        let cs = HEADER;
        let it = cs + nx as usize * ny as usize + 1;
        let ob = it + count;
        let ci = ObstacleField::axis(x, self.word(0), cell, nx) as i64;
        let cj = ObstacleField::axis(y, self.word(1), cell, ny) as i64;
        let (mut best, mut found) = (3.4e38f32, false);
        let rings = i64::from(nx.max(ny));
        for r in 0..rings {
            // Every centre bucketed in ring r was at least (r - 1) cells from the query's
            // clamped cell at the field's time.
            let lower = cell * (r - 1).max(0) as f32 - slack;
            if found && best <= lower {
                break;
            }
            for j in (cj - r).max(0)..=(cj + r).min(i64::from(ny) - 1) {
                // The ring's cells of row j: all of it on the ring's top and bottom rows, the
                // two ends elsewhere.
                let edge = (j - cj).abs() == r;
                let step = if edge || r == 0 { 1 } else { 2 * r };
                let mut i = ci - r;
                while i <= ci + r {
                    if i >= 0 && i < i64::from(nx) {
                        let c = j as usize * nx as usize + i as usize;
                        for s in self.bits(cs + c)..self.bits(cs + c + 1) {
                            let k = self.bits(it + s as usize) as usize;
                            let (ox, oy) = self.centre(ob, k, elapsed);
                            let d = ((x - ox) * (x - ox) + (y - oy) * (y - oy)).sqrt()
                                - self.word(ob + WORDS * k + 2);
                            if !found || d < best {
                                best = d;
                                found = true;
                            }
                        }
                    }
                    i += step;
                }
            }
        }
        best
    }
}

impl IndexedField {
    /// [`clearance`](Self::clearance) at `L` points, every trunk visited across the lanes: the
    /// same distances, computed the same way, so the same minimum. With one shared radius `r`
    /// the scan keeps the smallest squared distance to a centre and takes one square root.
    #[inline(always)]
    fn scan_block<const L: usize>(&self, args: &[[f32; L]; 3], count: usize) -> [f32; L] {
        let Some(r) = self.shared_radius else {
            return self.scan_min(args, count, 3.4e38, |d2, r| d2.sqrt() - r);
        };
        let mut best = self.scan_min(args, count, f32::INFINITY, |d2, _| d2);
        // A loop, not `array::map` (whose closure is not inlined into the engine's
        // instruction-set wrapper).
        for b in &mut best {
            *b = b.sqrt() - r;
        }
        best
    }

    /// The smallest `measure(squared distance to trunk k's centre, trunk k's radius)` over the
    /// trunks, lane by lane, from `init`. `measure` must be monotone in the distance.
    #[inline(always)]
    fn scan_min<const L: usize>(
        &self,
        args: &[[f32; L]; 3],
        count: usize,
        init: f32,
        measure: impl Fn(f32, f32) -> f32,
    ) -> [f32; L] {
        let ob = HEADER + self.bits(3) as usize * self.bits(4) as usize + 1 + count;
        let [xs, ys, es] = args;
        let bounded = self.bits(9) != 0;
        let walls = [self.word(10), self.word(11), self.word(12), self.word(13)];
        let mut best = [init; L];
        for k in 0..count {
            let base = ob + WORDS * k;
            let (px, py, r) = (self.word(base), self.word(base + 1), self.word(base + 2));
            let (vx, vy) = (self.word(base + 3), self.word(base + 4));
            if vx == 0.0 && vy == 0.0 {
                for ((b, x), y) in best.iter_mut().zip(xs).zip(ys) {
                    let m = measure((x - px) * (x - px) + (y - py) * (y - py), r);
                    *b = if m < *b { m } else { *b };
                }
            } else {
                for (((b, x), y), e) in best.iter_mut().zip(xs).zip(ys).zip(es) {
                    let (mut ox, mut oy) = (px + vx * e, py + vy * e);
                    if bounded {
                        ox = fold(ox, walls[0], walls[1]);
                        oy = fold(oy, walls[2], walls[3]);
                    }
                    let m = measure((x - ox) * (x - ox) + (y - oy) * (y - oy), r);
                    *b = if m < *b { m } else { *b };
                }
            }
        }
        best
    }
}

impl Environment for IndexedField {
    const WGSL: &'static str = include_str!("obstacles.wgsl");

    fn grid(&self, push: &mut dyn FnMut(f32)) {
        for &w in &self.words {
            push(w);
        }
    }
}

impl Query<3> for IndexedField {
    const WGSL_NAME: &'static str = "obstacle_clearance";

    #[inline(always)]
    fn query(&self, [x, y, elapsed]: [f32; 3]) -> f32 {
        self.clearance(x, y, elapsed)
    }

    /// A small forest is scanned across the lanes; a large one searched lane by lane. Inlined,
    /// so the scan is compiled for the engine path's instruction set.
    #[inline(always)]
    fn query_block<const L: usize>(&self, args: &[[f32; L]; 3]) -> [f32; L] {
        let count = self.bits(5) as usize;
        if count == 0 {
            return [1e6; L];
        }
        if count <= SCAN_MAX {
            return self.scan_block(args, count);
        }
        let mut out = [0.0; L];
        for (l, o) in out.iter_mut().enumerate() {
            *o = self.ring_search(args[0][l], args[1][l], args[2][l]);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::models::HostCylinder;

    /// A pseudo-random forest of `n` trunks in `[0, 40] x [-8, 8]`, moving when `speed > 0`.
    fn forest(n: usize, speed: f64, t: f64) -> ObstacleField {
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let trunks: Vec<HostCylinder> = (0..n)
            .map(|_| {
                let a = next() * core::f64::consts::TAU;
                HostCylinder {
                    x: next() * 40.0,
                    y: next() * 16.0 - 8.0,
                    radius: 0.1 + 0.4 * next(),
                    vx: speed * a.cos(),
                    vy: speed * a.sin(),
                }
            })
            .collect();
        let bounds = (speed > 0.0).then_some([0.0, 40.0, -8.0, 8.0]);
        ObstacleField::at_time([0.0, -8.0], 2.0, [20, 8], &trunks, bounds, t)
    }

    /// The ring search returns what a scan of every trunk does, inside the grid, outside it,
    /// in a static and a moving forest, at elapsed times up to a horizon and back; so does the
    /// field's own scan of a small forest.
    #[test]
    fn the_ring_search_finds_the_nearest_surface_of_a_full_scan() {
        for (speed, t) in [(0.0, 0.0), (3.0, 0.0), (3.0, 7.3)] {
            let field = forest(60, speed, t);
            let index = IndexedField::new(&field).unwrap();
            for q in 0..400 {
                let s = f64::from(q);
                let x = ((s * 0.37).sin() * 26.0 + 20.0) as f32;
                let y = ((s * 0.53).cos() * 12.0) as f32;
                let elapsed = ((s * 0.11).sin() * 2.5) as f32;
                let got = index.ring_search(x, y, elapsed);
                let want = field.clearance_scan(x, y, elapsed);
                assert_eq!(got, want, "speed {speed} t {t} at ({x}, {y}, {elapsed})");
                // 60 trunks: the point query scans, to the same value.
                assert_eq!(index.clearance(x, y, elapsed), got);
                assert_eq!(index.query([x, y, elapsed]), got);
            }
        }
        assert_eq!(IndexedField::empty().clearance(1.0, 2.0, 0.5), 1e6);
    }

    /// A block of queries gives each point's own answer, which is the ring search's: scanned
    /// for a small forest (static, moving with and without walls, one radius or many),
    /// searched for a large one.
    #[test]
    fn block_queries_equal_the_point_queries() {
        const L: usize = 16;
        let mut unbounded = forest(30, 3.0, 2.0);
        unbounded.bounds = None;
        let shared = |speed: f64| {
            let mut f = forest(30, speed, 2.0);
            for c in &mut f.cylinders {
                c[2] = 0.25;
            }
            f
        };
        let fields = [
            forest(30, 0.0, 0.0),
            forest(30, 3.0, 2.0),
            unbounded,
            shared(0.0),
            shared(3.0),
            forest(SCAN_MAX + 40, 3.0, 2.0),
        ];
        for field in &fields {
            let index = IndexedField::new(field).unwrap();
            let same = field.cylinders.iter().all(|c| c[2] == 0.25);
            assert_eq!(
                index.shared_radius.is_some(),
                same,
                "{:?}",
                index.shared_radius
            );
            for q in 0..40 {
                let s = f64::from(q) * L as f64;
                let args: [[f32; L]; 3] = core::array::from_fn(|i| {
                    core::array::from_fn(|l| {
                        let s = s + l as f64;
                        match i {
                            0 => ((s * 0.37).sin() * 26.0 + 20.0) as f32,
                            1 => ((s * 0.53).cos() * 12.0) as f32,
                            _ => ((s * 0.11).sin() * 2.5) as f32,
                        }
                    })
                });
                let got = index.query_block(&args);
                for l in 0..L {
                    let (x, y, e) = (args[0][l], args[1][l], args[2][l]);
                    let want = index.clearance(x, y, e);
                    assert_eq!(got[l], want, "{} trunks, lane {l}", field.cylinders.len());
                    assert_eq!(index.ring_search(x, y, e), want, "ring search, lane {l}");
                }
            }
        }
        assert_eq!(
            IndexedField::empty().query_block(&[[0.5f32; 4]; 3]),
            [1e6; 4]
        );
    }

    #[test]
    fn fields_that_cannot_be_indexed_are_refused() {
        let mut f = forest(4, 3.0, 0.0);
        f.velocities.pop();
        assert_eq!(
            IndexedField::new(&f),
            Err(FieldError::Velocities {
                cylinders: 4,
                velocities: 3
            })
        );
        let mut f = forest(4, 0.0, 0.0);
        f.cell = 0.0;
        assert_eq!(IndexedField::new(&f), Err(FieldError::Geometry));
        let mut f = forest(4, 0.0, 0.0);
        f.cylinders[2][1] = f32::NAN;
        assert_eq!(IndexedField::new(&f), Err(FieldError::NotFinite));
        let f = forest(4, 3.0, 1.5);
        let index = IndexedField::new(&f).unwrap();
        assert_eq!(index.time(), 1.5);
        let mut words = Vec::new();
        index.grid(&mut |w| words.push(w));
        assert_eq!(words, f.to_grid().unwrap());
    }
}
