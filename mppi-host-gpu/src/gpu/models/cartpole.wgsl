// Cart-pole under desired-velocity control (Sec. VI.A): x = (p, p_dot, theta, theta_dot),
// theta = 0 hangs down. p_ddot = gain (v - p_dot); the pole of length l on the accelerating
// cart: theta_ddot = -(p_ddot cos(theta) + g sin(theta)) / l.
// q = w_p p^2 + w_theta (1 + cos theta)^2 + w_thetadot theta_dot^2 + w_pdot p_dot^2.

struct Params {
    gravity: f32,
    length: f32,
    gain: f32,
    w_p: f32,
    w_theta: f32,
    w_thetadot: f32,
    w_pdot: f32,
    w_terminal: f32,
}

fn model_step(x: ptr<function, array<f32, NX>>, v: array<f32, NU>, t: f32, dt: f32) {
    let pd = (*x)[1];
    let th = (*x)[2];
    let thd = (*x)[3];
    let c = cos(th);
    let s = sin(th);
    let l = params.length;
    // f + G v, written as the Rust model's drift and control matrix.
    let f1 = -params.gain * pd;
    let f3 = (params.gain * pd * c - params.gravity * s) / l;
    let g1 = params.gain;
    let g3 = -params.gain * c / l;
    (*x)[0] = (*x)[0] + pd * dt;
    (*x)[1] = pd + (f1 + g1 * v[0]) * dt;
    (*x)[2] = th + thd * dt;
    (*x)[3] = thd + (f3 + g3 * v[0]) * dt;
}

fn cartpole_q(x: ptr<function, array<f32, NX>>) -> f32 {
    let up = 1.0 + cos((*x)[2]);
    return params.w_p * (*x)[0] * (*x)[0] + params.w_theta * up * up
        + params.w_thetadot * (*x)[3] * (*x)[3] + params.w_pdot * (*x)[1] * (*x)[1];
}

fn model_running(x: ptr<function, array<f32, NX>>, step: u32) -> f32 {
    return cartpole_q(x);
}

fn model_terminal(x: ptr<function, array<f32, NX>>) -> f32 {
    return params.w_terminal * cartpole_q(x);
}

fn model_terminated(x: ptr<function, array<f32, NX>>) -> bool {
    return false;
}
