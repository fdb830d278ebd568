//! Tests of the obstacle fields and grids.

use super::*;

fn brute_nearest(
    obs: &[Cylinder<f64>],
    x: f64,
    y: f64,
    t: f64,
    b: Option<&Rect<f64>>,
) -> (usize, f64) {
    let mut best = (usize::MAX, f64::INFINITY);
    for (k, o) in obs.iter().enumerate() {
        let (ox, oy) = o.position_at(t, b);
        let d = ((x - ox).powi(2) + (y - oy).powi(2)).sqrt() - o.radius;
        if d < best.1 {
            best = (k, d);
        }
    }
    best
}

/// 64 cylinders scattered over [0, 40] x [-10, 10] by a small LCG (no dependency needed).
fn scatter(moving: bool) -> [Cylinder<f64>; 64] {
    let mut s: u64 = 12345;
    let mut next = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    core::array::from_fn(|_| {
        let (x, y, r) = (next() * 40.0, next() * 20.0 - 10.0, 0.2 + 0.4 * next());
        let a = next() * core::f64::consts::TAU;
        let v = if moving { 3.0 } else { 0.0 };
        Cylinder {
            x,
            y,
            radius: r,
            vx: v * a.cos(),
            vy: v * a.sin(),
        }
    })
}

#[test]
fn nearest_matches_brute_force_static_and_moving() {
    let area = Rect {
        x_min: 0.0,
        x_max: 40.0,
        y_min: -10.0,
        y_max: 10.0,
    };
    for moving in [false, true] {
        let obs = scatter(moving);
        let layout = GridLayout::covering(&area, 3.0);
        let mut starts = [0u32; 128];
        let mut items = [0u32; 64];
        let cells = layout.cells();
        let grid = ObstacleGrid::build(
            layout,
            &obs,
            1.0,
            Some(area),
            &mut starts[..cells + 1],
            &mut items,
        )
        .unwrap();
        let mut s: u64 = 99;
        for q in 0..500 {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
            let fx = (s >> 11) as f64 / (1u64 << 53) as f64;
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
            let fy = (s >> 11) as f64 / (1u64 << 53) as f64;
            // Include points well outside the grid and times away from the build time.
            let (x, y) = (fx * 60.0 - 10.0, fy * 40.0 - 20.0);
            let t = 1.0 + f64::from(q % 7) * 0.3;
            let n = grid.nearest(x, y, t).unwrap();
            let (_, d) = brute_nearest(&obs, x, y, t, Some(&area));
            assert!(
                (n.distance - d).abs() < 1e-12,
                "moving {moving} at ({x}, {y}, {t}): {} vs {d}",
                n.distance
            );
        }
    }
}

#[test]
fn within_finds_exactly_the_obstacles_in_range() {
    let area = Rect {
        x_min: 0.0,
        x_max: 40.0,
        y_min: -10.0,
        y_max: 10.0,
    };
    let obs = scatter(true);
    let layout = GridLayout::covering(&area, 4.0);
    let mut starts = [0u32; 128];
    let mut items = [0u32; 64];
    let cells = layout.cells();
    let grid = ObstacleGrid::build(
        layout,
        &obs,
        0.0,
        Some(area),
        &mut starts[..cells + 1],
        &mut items,
    )
    .unwrap();
    for (x, y, t) in [
        (5.0, 0.0, 0.0),
        (20.0, 3.0, 0.5),
        (39.0, -9.0, 2.0),
        (-5.0, 0.0, 0.0),
    ] {
        let mut found = [false; 64];
        grid.for_each_within(x, y, t, 5.0, |k, d| {
            assert!(d <= 5.0);
            found[k] = true;
        });
        for (k, o) in obs.iter().enumerate() {
            let (ox, oy) = o.position_at(t, Some(&area));
            let d = ((x - ox).powi(2) + (y - oy).powi(2)).sqrt() - o.radius;
            assert_eq!(found[k], d <= 5.0, "obstacle {k} at distance {d}");
        }
    }
}

#[test]
fn buckets_partition_the_obstacles() {
    let area = Rect {
        x_min: 0.0,
        x_max: 40.0,
        y_min: -10.0,
        y_max: 10.0,
    };
    let obs = scatter(false);
    let layout = GridLayout::covering(&area, 5.0);
    assert_eq!((layout.nx, layout.ny), (8, 4));
    let mut starts = [0u32; 33];
    let mut items = [0u32; 64];
    let grid = ObstacleGrid::build(layout, &obs, 0.0, None, &mut starts, &mut items).unwrap();
    let mut seen = [0u8; 64];
    for j in 0..4 {
        for i in 0..8 {
            for &k in grid.bucket(i, j) {
                seen[k as usize] += 1;
                let o = obs[k as usize];
                assert_eq!(layout.cell_of(o.x, o.y), (i, j));
            }
        }
    }
    assert!(seen.iter().all(|&c| c == 1));
}

#[test]
fn bad_buffers_and_geometry_are_errors() {
    let area = Rect {
        x_min: 0.0,
        x_max: 10.0,
        y_min: 0.0,
        y_max: 10.0,
    };
    let obs = [Cylinder::fixed(1.0, 1.0, 0.5)];
    let layout = GridLayout::covering(&area, 5.0);
    let mut starts = [0u32; 4];
    let mut items = [0u32; 1];
    assert_eq!(
        ObstacleGrid::build(layout, &obs, 0.0, None, &mut starts, &mut items).unwrap_err(),
        GridError::CellBufferSize {
            needed: 5,
            given: 4
        }
    );
    let mut starts = [0u32; 5];
    let mut none = [0u32; 0];
    assert!(matches!(
        ObstacleGrid::build(layout, &obs, 0.0, None, &mut starts, &mut none),
        Err(GridError::ItemBufferSize { .. })
    ));
    let bad = GridLayout {
        cell: 0.0,
        ..layout
    };
    assert_eq!(
        ObstacleGrid::build(bad, &obs, 0.0, None, &mut starts, &mut items).unwrap_err(),
        GridError::BadGeometry
    );
    let empty: [Cylinder<f64>; 0] = [];
    let g = ObstacleGrid::build(layout, &empty, 0.0, None, &mut starts, &mut items).unwrap();
    assert!(g.nearest(1.0, 1.0, 0.0).is_none());
}

#[test]
fn reflection_keeps_moving_obstacles_in_bounds_at_constant_speed() {
    let b = Rect {
        x_min: 0.0,
        x_max: 10.0,
        y_min: 0.0,
        y_max: 4.0,
    };
    let o = Cylinder::<f64> {
        x: 9.0,
        y: 1.0,
        radius: 0.3,
        vx: 3.0,
        vy: 0.0,
    };
    // After 1 s it has hit x = 10 and come back 2 m.
    let (x, y) = o.position_at(1.0, Some(&b));
    assert!((x - 8.0).abs() < 1e-12 && (y - 1.0).abs() < 1e-12);
    let o = Cylinder {
        x: 2.0,
        y: 2.0,
        radius: 0.3,
        vx: -2.1,
        vy: 1.3,
    };
    for i in 0..200 {
        let (x, y) = o.position_at(f64::from(i) * 0.37, Some(&b));
        assert!(b.contains(x, y));
    }
    assert_eq!(
        Cylinder::fixed(3.0, 4.0, 1.0).position_at(100.0, Some(&b)),
        (3.0, 4.0)
    );
}
