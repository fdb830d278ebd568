// The device-side obstacle grid: vertical cylinders, static or moving at constant velocity and
// reflecting off the walls of a rectangle, bucketed in a uniform grid (CSR) at the field's
// reference time and searched ring by ring like mppi-sim's ObstacleGrid::nearest: a query
// `elapsed` seconds after the reference time computes each visited centre at that instant and
// widens the stopping bound by max_speed * |elapsed|, so the answer is the exact nearest surface.
// `grid` layout (f32 words, u32 by bitcast):
// [x0, y0, cell, nx, ny, count, max_radius, max_speed, time, bounded, bx0, bx1, by0, by1, 0, 0],
// cell_start[nx * ny + 1], items[count], then (x, y, radius, vx, vy) per cylinder: centre and
// direction of travel at the reference time.

const OBSTACLE_HEADER: u32 = 16u;
const OBSTACLE_WORDS: u32 = 5u;

fn grid_u(i: u32) -> u32 {
    return bitcast<u32>(grid[i]);
}

fn grid_axis(v: f32, origin: f32, cell: f32, n: u32) -> u32 {
    let f = floor((v - origin) / cell);
    if (f >= 0.0) {
        return min(u32(min(f, 4.0e9)), n - 1u);
    }
    return 0u;
}

// The reference time of the field's centres.
fn obstacle_time() -> f32 {
    return grid[8];
}

// `s` folded into [lo, hi] by mirror reflection (mppi-sim's reflect).
fn obstacle_fold(s: f32, lo: f32, hi: f32) -> f32 {
    let span = hi - lo;
    if (!(span > 0.0)) {
        return lo;
    }
    let period = span + span;
    var u = s - lo;
    u = u - floor(u / period) * period;
    if (u > span) {
        return lo + period - u;
    }
    return lo + u;
}

// Cylinder k's centre `elapsed` seconds after the reference time (Cylinder::position_at).
fn obstacle_centre(ob: u32, k: u32, elapsed: f32) -> vec2<f32> {
    let base = ob + OBSTACLE_WORDS * k;
    let p = vec2<f32>(grid[base], grid[base + 1u]);
    let v = vec2<f32>(grid[base + 3u], grid[base + 4u]);
    if (v.x == 0.0 && v.y == 0.0) {
        return p;
    }
    let q = p + v * elapsed;
    if (grid_u(9u) == 0u) {
        return q;
    }
    return vec2<f32>(obstacle_fold(q.x, grid[10], grid[11]), obstacle_fold(q.y, grid[12], grid[13]));
}

// The last query of this invocation: a step asks for the same position at the same time twice
// (crash check, then cost), and the ring search is the costly part of the forest cost.
var<private> clearance_key: vec3<u32> = vec3<u32>(0xffffffffu, 0xffffffffu, 0xffffffffu);
var<private> clearance_val: f32 = 0.0;

// Distance from (x, y) to the nearest trunk surface `elapsed` seconds after the field's
// reference time (negative inside), 1e6 without trunks.
fn obstacle_clearance(x: f32, y: f32, elapsed: f32) -> f32 {
    let key = vec3<u32>(bitcast<u32>(x), bitcast<u32>(y), bitcast<u32>(elapsed));
    if (all(key == clearance_key)) {
        return clearance_val;
    }
    let d = obstacle_clearance_search(x, y, elapsed);
    clearance_key = key;
    clearance_val = d;
    return d;
}

fn obstacle_clearance_search(x: f32, y: f32, elapsed: f32) -> f32 {
    let count = grid_u(5u);
    if (count == 0u) {
        return 1e6;
    }
    let cell = grid[2];
    let nx = grid_u(3u);
    let ny = grid_u(4u);
    // How far any centre can be from where it was bucketed, plus the largest radius.
    let slack = grid[7] * abs(elapsed) + grid[6];
    let cs = OBSTACLE_HEADER;
    let it = cs + nx * ny + 1u;
    let ob = it + count;
    let ci = i32(grid_axis(x, grid[0], cell, nx));
    let cj = i32(grid_axis(y, grid[1], cell, ny));
    var best = 3.4e38;
    var found = false;
    let rings = i32(max(nx, ny));
    for (var r = 0; r < rings; r++) {
        // Every centre bucketed in ring r was at least (r - 1) cells from the query's clamped
        // cell at the reference time.
        let lower = cell * f32(max(r - 1, 0)) - slack;
        if (found && best <= lower) {
            break;
        }
        for (var j = max(cj - r, 0); j <= min(cj + r, i32(ny) - 1); j++) {
            for (var i = max(ci - r, 0); i <= min(ci + r, i32(nx) - 1); i++) {
                if (max(abs(i - ci), abs(j - cj)) != r) {
                    continue;
                }
                let c = u32(j) * nx + u32(i);
                for (var s = grid_u(cs + c); s < grid_u(cs + c + 1u); s++) {
                    let k = grid_u(it + s);
                    let o = obstacle_centre(ob, k, elapsed);
                    let d = sqrt((x - o.x) * (x - o.x) + (y - o.y) * (y - o.y))
                        - grid[ob + OBSTACLE_WORDS * k + 2u];
                    if (!found || d < best) {
                        best = d;
                        found = true;
                    }
                }
            }
        }
    }
    return best;
}
