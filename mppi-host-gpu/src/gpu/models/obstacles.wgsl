// The device-side obstacle grid: static vertical cylinders bucketed in a uniform grid (CSR),
// searched ring by ring like mppi-sim's ObstacleGrid::nearest. `grid` layout (f32 words, u32
// by bitcast): [x0, y0, cell, nx, ny, count, max_radius, 0], cell_start[nx * ny + 1],
// items[count], then (x, y, radius) per cylinder.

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

// The last query of this invocation: a step asks for the same position twice (crash check,
// then cost), and the ring search is the costly part of the forest cost.
var<private> clearance_key: vec2<u32> = vec2<u32>(0xffffffffu, 0xffffffffu);
var<private> clearance_val: f32 = 0.0;

// Distance from (x, y) to the nearest trunk surface (negative inside), 1e6 without trunks.
fn obstacle_clearance(x: f32, y: f32) -> f32 {
    let key = vec2<u32>(bitcast<u32>(x), bitcast<u32>(y));
    if (all(key == clearance_key)) {
        return clearance_val;
    }
    let d = obstacle_clearance_search(x, y);
    clearance_key = key;
    clearance_val = d;
    return d;
}

fn obstacle_clearance_search(x: f32, y: f32) -> f32 {
    let count = grid_u(5u);
    if (count == 0u) {
        return 1e6;
    }
    let cell = grid[2];
    let nx = grid_u(3u);
    let ny = grid_u(4u);
    let slack = grid[6];
    let cs = 8u;
    let it = cs + nx * ny + 1u;
    let ob = it + count;
    let ci = i32(grid_axis(x, grid[0], cell, nx));
    let cj = i32(grid_axis(y, grid[1], cell, ny));
    var best = 3.4e38;
    var found = false;
    let rings = i32(max(nx, ny));
    for (var r = 0; r < rings; r++) {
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
                    let ox = grid[ob + 3u * k];
                    let oy = grid[ob + 3u * k + 1u];
                    let d = sqrt((x - ox) * (x - ox) + (y - oy) * (y - oy)) - grid[ob + 3u * k + 2u];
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
