// The Appendix E quadrotor (mppi-sim/src/models/quadrotor.rs), one vehicle in its 16-state
// layout (r, r_dot, Phi, omega, Omega), and the Sec. VI.C forest cost of one vehicle.
// Needs `params` with the fields of QuadParams and obstacle_clearance() (obstacles.wgsl).
// The rotors are commanded v + control_offset: Omega_dot = k_m (Omega_0 - Omega) + k_m v, the
// Rust model's drift plus its control effect.

fn quad_step(x: ptr<function, array<f32, 16>>, v: array<f32, 4>, dt: f32) {
    let phi = (*x)[6];
    let theta = (*x)[7];
    let psi = (*x)[8];
    let om = vec3<f32>((*x)[9], (*x)[10], (*x)[11]);
    var thrust: array<f32, 4>;
    var drag: array<f32, 4>;
    for (var i = 0u; i < 4u; i++) {
        let w = (*x)[12u + i];
        thrust[i] = params.thrust_constant * w * w;
        drag[i] = params.moment_constant * w * w;
    }
    let total = (thrust[0] + thrust[1] + thrust[2] + thrust[3]) / params.mass;
    let sf = sin(phi);
    let cf0 = cos(phi);
    let st = sin(theta);
    let ct = cos(theta);
    let sp = sin(psi);
    let cp = cos(psi);
    let col2 = vec3<f32>(cp * st + ct * sf * sp, sp * st - cp * ct * sf, cf0 * ct);
    let accel = col2 * total - vec3<f32>(0.0, 0.0, params.gravity);
    var cf = cf0;
    if (abs(cf) < 1e-6) {
        cf = select(1e-6, -1e-6, cf < 0.0);
    }
    let phi_dot = ct * om.x + st * om.z;
    let psi_dot = (ct * om.z - st * om.x) / cf;
    let theta_dot = om.y - sf * psi_dot;
    let torque = vec3<f32>(
        params.arm_length * (thrust[1] - thrust[3]),
        params.arm_length * (thrust[2] - thrust[0]),
        drag[0] - drag[1] + drag[2] - drag[3],
    );
    let inertia = vec3<f32>(params.ixx, params.iyy, params.izz);
    let i_om = inertia * om;
    let cr = vec3<f32>(om.y * i_om.z - om.z * i_om.y, om.z * i_om.x - om.x * i_om.z, om.x * i_om.y - om.y * i_om.x);
    let om_dot = (torque - cr) / inertia;
    var dx: array<f32, 16>;
    dx[0] = (*x)[3];
    dx[1] = (*x)[4];
    dx[2] = (*x)[5];
    dx[3] = accel.x;
    dx[4] = accel.y;
    dx[5] = accel.z;
    dx[6] = phi_dot;
    dx[7] = theta_dot;
    dx[8] = psi_dot;
    dx[9] = om_dot.x;
    dx[10] = om_dot.y;
    dx[11] = om_dot.z;
    for (var i = 0u; i < 4u; i++) {
        dx[12u + i] = params.motor_gain * (params.control_offset - (*x)[12u + i]) + params.motor_gain * v[i];
    }
    for (var s = 0u; s < 16u; s++) {
        (*x)[s] = (*x)[s] + dx[s] * dt;
    }
}

// ForestScene::crashed, the trunks `elapsed` seconds after the field's reference time.
fn forest_crashed(p: vec3<f32>, elapsed: f32) -> bool {
    return p.z <= params.ground_height || obstacle_clearance(p.x, p.y, elapsed) < params.vehicle_radius;
}

// One vehicle's q (ForestScene::vehicle_cost), the trunks `elapsed` seconds after the field's
// reference time.
fn forest_vehicle_cost(p: vec3<f32>, v: vec3<f32>, psi: f32, goal: vec3<f32>, elapsed: f32) -> f32 {
    let e = p - goal;
    let clearance = obstacle_clearance(p.x, p.y, elapsed);
    let crash = p.z <= params.ground_height || clearance < params.vehicle_radius;
    let d = max(clearance, 0.0);
    var q = params.w_horizontal * (e.x * e.x + e.y * e.y) + params.w_altitude * e.z * e.z
        + params.w_yaw * psi * psi + params.w_velocity * dot(v, v)
        + params.w_obstacle * exp(-d / params.obstacle_scale);
    if (crash) {
        q += params.w_crash;
    }
    return q;
}
