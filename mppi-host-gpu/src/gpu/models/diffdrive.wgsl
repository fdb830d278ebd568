// MPPI-Generic's diff-drive benchmark robot: x = (p_x, p_y, yaw), u = (v, omega) with the wheel
// speeds w_{r,l} = (v +- omega b / 2) / r, so p_dot = r (w_r + w_l) / 2 (cos, sin), yaw_dot =
// r (w_r - w_l) / b: with r = b = 1 m this is (v cos yaw, v sin yaw, omega).
// q = w_pos |p - goal|^2 + w_yaw (yaw - goal_yaw)^2 + w_obstacle costmap(p) (bilinear).
// grid: [x0, y0, resolution, nx, ny, 0, 0, 0] then nx * ny cell-centre values, row-major in y
// ((x0, y0) is the centre of cell (0, 0)), as the CPU engine's batch::diffdrive::Costmap.

struct Params {
    wheel_radius: f32,
    wheel_base: f32,
    goal_x: f32,
    goal_y: f32,
    goal_yaw: f32,
    w_pos: f32,
    w_yaw: f32,
    w_obstacle: f32,
}

fn costmap_at(x: f32, y: f32) -> f32 {
    let nx = bitcast<u32>(grid[3]);
    let ny = bitcast<u32>(grid[4]);
    let res = grid[2];
    let gx = clamp((x - grid[0]) / res, 0.0, f32(nx - 1u));
    let gy = clamp((y - grid[1]) / res, 0.0, f32(ny - 1u));
    let ix = u32(gx);
    let iy = u32(gy);
    let fx = gx - f32(ix);
    let fy = gy - f32(iy);
    let jx = min(ix + 1u, nx - 1u);
    let jy = min(iy + 1u, ny - 1u);
    let c00 = grid[8u + iy * nx + ix];
    let c10 = grid[8u + iy * nx + jx];
    let c01 = grid[8u + jy * nx + ix];
    let c11 = grid[8u + jy * nx + jx];
    let a = c00 + fx * (c10 - c00);
    let b = c01 + fx * (c11 - c01);
    return a + fy * (b - a);
}

fn model_step(x: ptr<function, array<f32, NX>>, v: array<f32, NU>, t: f32, dt: f32) {
    let r = params.wheel_radius;
    let b = params.wheel_base;
    let wr = (v[0] + v[1] * b * 0.5) / r;
    let wl = (v[0] - v[1] * b * 0.5) / r;
    let speed = r * (wr + wl) * 0.5;
    let yaw = (*x)[2];
    (*x)[0] = (*x)[0] + speed * cos(yaw) * dt;
    (*x)[1] = (*x)[1] + speed * sin(yaw) * dt;
    (*x)[2] = yaw + r * (wr - wl) / b * dt;
}

fn model_running(x: ptr<function, array<f32, NX>>, step: u32) -> f32 {
    let ex = (*x)[0] - params.goal_x;
    let ey = (*x)[1] - params.goal_y;
    let ea = (*x)[2] - params.goal_yaw;
    return params.w_pos * (ex * ex + ey * ey) + params.w_yaw * ea * ea
        + params.w_obstacle * costmap_at((*x)[0], (*x)[1]);
}

fn model_terminal(x: ptr<function, array<f32, NX>>) -> f32 {
    return 0.0;
}

fn model_terminated(x: ptr<function, array<f32, NX>>) -> bool {
    return false;
}
