// Cart-pole under desired-velocity control (Sec. VI.A), mppi-sim's CartPoleVelocity layout
// x = (p, theta, p_dot, theta_dot),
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
    let th = (*x)[1];
    let pd = (*x)[2];
    let thd = (*x)[3];
    let c = cos(th);
    let s = sin(th);
    let l = params.length;
    // f + G v, written as the Rust model's drift and control matrix.
    let f2 = -params.gain * pd;
    let f3 = (params.gain * pd * c - params.gravity * s) / l;
    let g2 = params.gain;
    let g3 = -params.gain * c / l;
    (*x)[0] = (*x)[0] + pd * dt;
    (*x)[1] = th + thd * dt;
    (*x)[2] = pd + (f2 + g2 * v[0]) * dt;
    (*x)[3] = thd + (f3 + g3 * v[0]) * dt;
}

fn cartpole_q(x: ptr<function, array<f32, NX>>) -> f32 {
    let up = 1.0 + cos((*x)[1]);
    return params.w_p * (*x)[0] * (*x)[0] + params.w_theta * up * up
        + params.w_thetadot * (*x)[3] * (*x)[3] + params.w_pdot * (*x)[2] * (*x)[2];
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
