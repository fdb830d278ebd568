// One vehicle of a quadrotor team (Sec. VI.D, mppi-sim's TeamForestCost): its forest cost plus,
// for every later vehicle l > j, the separation penalty and the pairwise crash term, so the
// shares of all vehicles sum to the team's q. Needs team_position(l) and the constant M.

// Index of vehicle j's state s in mppi-sim's partitioned team layout
// (bodies 12 M, then rotors 4 M).
fn vehicle_index(j: u32, s: u32) -> u32 {
    if (s < 12u) {
        return 12u * j + s;
    }
    return 12u * M + 4u * j + (s - 12u);
}

fn vehicle_step(x: ptr<function, array<f32, 16>>, v: array<f32, 4>, t: f32, dt: f32) {
    quad_step(x, v, dt);
    quad_steps += 1u;
}

fn vehicle_running(j: u32, x: ptr<function, array<f32, 16>>, step: u32) -> f32 {
    let p = vec3<f32>((*x)[0], (*x)[1], (*x)[2]);
    let v = vec3<f32>((*x)[3], (*x)[4], (*x)[5]);
    var q = forest_vehicle_cost(p, v, (*x)[8], quad_goal(j), quad_elapsed(step + 1u));
    let limit = params.vehicle_radius + params.vehicle_radius;
    for (var l = j + 1u; l < M; l++) {
        let r = length(p - team_position(l));
        if (r < params.separation_distance) {
            let gap = params.separation_distance - r;
            q += params.separation_weight * gap * gap;
        }
        if (r < limit) {
            q += params.w_crash;
        }
    }
    return q;
}

fn vehicle_terminal(j: u32, x: ptr<function, array<f32, 16>>) -> f32 {
    return 0.0;
}

fn vehicle_terminated(j: u32, x: ptr<function, array<f32, 16>>) -> bool {
    let p = vec3<f32>((*x)[0], (*x)[1], (*x)[2]);
    if (forest_crashed(p, quad_elapsed(quad_steps))) {
        return true;
    }
    let limit = params.vehicle_radius + params.vehicle_radius;
    for (var l = 0u; l < M; l++) {
        if (l != j && length(p - team_position(l)) < limit) {
            return true;
        }
    }
    return false;
}
