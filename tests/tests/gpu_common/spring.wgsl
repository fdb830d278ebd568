struct Params { k: f32, goal: f32, }

fn model_step(x: ptr<function, array<f32, NX>>, v: array<f32, NU>, t: f32, dt: f32) {
    // one Euler step, as your Rust Dynamics::step: x + (f(x) + G(x) v) dt
    let p = (*x)[0];
    (*x)[0] = p + (*x)[1] * dt;
    (*x)[1] = (*x)[1] + (-params.k * p + v[0]) * dt;
}
fn model_running(x: ptr<function, array<f32, NX>>, step: u32) -> f32 {
    let e = (*x)[0] - params.goal;
    return e * e;                          // q(x_{i+1}) per unit time; the engine multiplies by dt
}
fn model_terminal(x: ptr<function, array<f32, NX>>) -> f32 { return 0.0; }
fn model_terminated(x: ptr<function, array<f32, NX>>, steps: u32) -> bool { return false; }
