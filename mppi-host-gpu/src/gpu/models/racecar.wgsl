// The Appendix D race car as mppi-sim's RaceCar (bicycle model, Fiala brush tires, first-order
// steering and drive-force lags), x = (x, y, psi, v_x, v_y, r, delta, F_x), u = (delta_des,
// F_x_des); cost RaceTrackCost: q = w_track d^2 + w_speed (v_x - v_target)^2,
// d = |(x / a)^2 + (y / b)^2 - 1|.

struct Params {
    mass: f32,
    yaw_inertia: f32,
    front_axle: f32,
    rear_axle: f32,
    cornering_stiffness: f32,
    friction: f32,
    steer_gain: f32,
    force_gain: f32,
    min_speed: f32,
    gravity: f32,
    semi_axis_x: f32,
    semi_axis_y: f32,
    w_track: f32,
    target_speed: f32,
    w_speed: f32,
    _pad: f32,
}

fn fiala(alpha: f32, c: f32, mu: f32, fz: f32, xi: f32) -> f32 {
    let f_max = xi * mu * fz;
    if (!(f_max > 0.0)) {
        return 0.0;
    }
    let t = tan(alpha);
    let t_slide = 3.0 * f_max / c;
    if (abs(t) < t_slide) {
        return -c * t + c * c / (3.0 * f_max) * abs(t) * t - c * c * c / (27.0 * f_max * f_max) * t * t * t;
    }
    if (alpha > 0.0) {
        return -f_max;
    }
    return f_max;
}

fn model_step(x: ptr<function, array<f32, NX>>, v: array<f32, NU>, t: f32, dt: f32) {
    let psi = (*x)[2];
    let vx = (*x)[3];
    let vy = (*x)[4];
    let r = (*x)[5];
    let delta = (*x)[6];
    let fx_state = (*x)[7];
    let vv = max(vx, params.min_speed);
    let beta = vy / vv;
    let alpha_f = atan(beta + params.front_axle * r / vv) - delta;
    let alpha_r = atan(beta - params.rear_axle * r / vv);
    let wsum = params.front_axle + params.rear_axle;
    let fz_f = params.mass * params.gravity * params.rear_axle / wsum;
    let fz_r = params.mass * params.gravity * params.front_axle / wsum;
    let mu = params.friction;
    let limit = mu * fz_r;
    let f_x = min(max(fx_state, -limit), limit);
    var ratio = 0.0;
    if (limit > 0.0) {
        ratio = f_x / limit;
    }
    let xi = sqrt(max(1.0 - ratio * ratio, 1e-4));
    let c = params.cornering_stiffness;
    let f_yf = fiala(alpha_f, c, mu, fz_f, 1.0);
    let f_yr = fiala(alpha_r, c, mu, fz_r, xi);
    let sp = sin(psi);
    let cp = cos(psi);
    let sd = sin(delta);
    let cd = cos(delta);
    let m = params.mass;
    var dx: array<f32, 8>;
    dx[0] = vx * cp - vy * sp;
    dx[1] = vx * sp + vy * cp;
    dx[2] = r;
    dx[3] = (f_x - f_yf * sd) / m + r * vy;
    dx[4] = (f_yf * cd + f_yr) / m - r * vx;
    dx[5] = (params.front_axle * f_yf * cd - params.rear_axle * f_yr) / params.yaw_inertia;
    dx[6] = -params.steer_gain * delta + params.steer_gain * v[0];
    dx[7] = -params.force_gain * fx_state + params.force_gain * v[1];
    for (var s = 0u; s < 8u; s++) {
        (*x)[s] = (*x)[s] + dx[s] * dt;
    }
}

fn model_running(x: ptr<function, array<f32, NX>>, step: u32) -> f32 {
    let u = (*x)[0] / params.semi_axis_x;
    let w = (*x)[1] / params.semi_axis_y;
    let d = abs(u * u + w * w - 1.0);
    let e = (*x)[3] - params.target_speed;
    return params.w_track * d * d + params.w_speed * e * e;
}

fn model_terminal(x: ptr<function, array<f32, NX>>) -> f32 {
    return 0.0;
}

fn model_terminated(x: ptr<function, array<f32, NX>>) -> bool {
    return false;
}
