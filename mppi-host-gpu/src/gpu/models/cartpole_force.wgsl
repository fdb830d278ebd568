// Cart-pole under motor-force control (Appendix C), mppi-sim's CartPoleForce layout
// x = (x, x_dot, theta, theta_dot, f), u = f_des, f_dot = k (f_des - f); cost CartPoleCost.

struct Params {
    cart_mass: f32,
    pole_mass: f32,
    length: f32,
    gravity: f32,
    motor_gain: f32,
    w_p: f32,
    w_theta: f32,
    w_pdot: f32,
    w_thetadot: f32,
    _pad0: f32,
    _pad1: f32,
    _pad2: f32,
}

fn model_step(x: ptr<function, array<f32, NX>>, v: array<f32, NU>, t: f32, dt: f32) {
    let xd = (*x)[1];
    let th = (*x)[2];
    let thd = (*x)[3];
    let f = (*x)[4];
    let mc = params.cart_mass;
    let mp = params.pole_mass;
    let l = params.length;
    let g = params.gravity;
    let s = sin(th);
    let c = cos(th);
    let d = mc + mp * s * s;
    let x_ddot = (f + mp * s * (l * thd * thd + g * c)) / d;
    let th_ddot = (-f * c - mp * l * thd * thd * c * s - (mc + mp) * g * s) / (l * d);
    (*x)[0] = (*x)[0] + xd * dt;
    (*x)[1] = xd + x_ddot * dt;
    (*x)[2] = th + thd * dt;
    (*x)[3] = thd + th_ddot * dt;
    (*x)[4] = f + (-params.motor_gain * f + params.motor_gain * v[0]) * dt;
}

fn model_running(x: ptr<function, array<f32, NX>>, step: u32) -> f32 {
    let up = 1.0 + cos((*x)[2]);
    return params.w_p * (*x)[0] * (*x)[0] + params.w_theta * up * up
        + params.w_thetadot * (*x)[3] * (*x)[3] + params.w_pdot * (*x)[1] * (*x)[1];
}

fn model_terminal(x: ptr<function, array<f32, NX>>) -> f32 {
    return 0.0;
}

fn model_terminated(x: ptr<function, array<f32, NX>>) -> bool {
    return false;
}
