// The team in one invocation per rollout: the vehicle functions over the stacked state.

const M: u32 = NX / 16u;
var<private> team_p: array<vec3<f32>, M>;

fn team_position(l: u32) -> vec3<f32> {
    return team_p[l];
}

fn team_gather(x: ptr<function, array<f32, NX>>, j: u32) -> array<f32, 16> {
    var s: array<f32, 16>;
    for (var k = 0u; k < 16u; k++) {
        s[k] = (*x)[vehicle_index(j, k)];
    }
    return s;
}

fn team_load_positions(x: ptr<function, array<f32, NX>>) {
    for (var j = 0u; j < M; j++) {
        team_p[j] = vec3<f32>((*x)[12u * j], (*x)[12u * j + 1u], (*x)[12u * j + 2u]);
    }
}

fn model_step(x: ptr<function, array<f32, NX>>, v: array<f32, NU>, t: f32, dt: f32) {
    for (var j = 0u; j < M; j++) {
        var s = team_gather(x, j);
        var vj: array<f32, 4>;
        for (var c = 0u; c < 4u; c++) {
            vj[c] = v[4u * j + c];
        }
        quad_step(&s, vj, dt);
        for (var k = 0u; k < 16u; k++) {
            (*x)[vehicle_index(j, k)] = s[k];
        }
    }
    quad_steps += 1u;
}

fn model_running(x: ptr<function, array<f32, NX>>, step: u32) -> f32 {
    team_load_positions(x);
    var q = 0.0;
    for (var j = 0u; j < M; j++) {
        var s = team_gather(x, j);
        q += vehicle_running(j, &s, step);
    }
    return q;
}

fn model_terminal(x: ptr<function, array<f32, NX>>) -> f32 {
    return 0.0;
}

fn model_terminated(x: ptr<function, array<f32, NX>>, steps: u32) -> bool {
    team_load_positions(x);
    for (var j = 0u; j < M; j++) {
        var s = team_gather(x, j);
        if (vehicle_terminated(j, &s)) {
            return true;
        }
    }
    return false;
}
