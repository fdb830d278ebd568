// One quadrotor in the forest (Sec. VI.C): x as mppi-sim's Quadrotor, cost ForestCost. The cost
// of step i dates the trunks at start_time + (i + 1) dt; the crash check after the n-th step at
// start_time + n dt (n = 0: the initial state).

fn model_step(x: ptr<function, array<f32, NX>>, v: array<f32, NU>, t: f32, dt: f32) {
    quad_step(x, v, dt);
    quad_steps += 1u;
}

fn model_running(x: ptr<function, array<f32, NX>>, step: u32) -> f32 {
    let p = vec3<f32>((*x)[0], (*x)[1], (*x)[2]);
    let v = vec3<f32>((*x)[3], (*x)[4], (*x)[5]);
    return forest_vehicle_cost(p, v, (*x)[8], quad_goal(0u), quad_elapsed(step + 1u));
}

fn model_terminal(x: ptr<function, array<f32, NX>>) -> f32 {
    return 0.0;
}

fn model_terminated(x: ptr<function, array<f32, NX>>, steps: u32) -> bool {
    return forest_crashed(vec3<f32>((*x)[0], (*x)[1], (*x)[2]), quad_elapsed(quad_steps));
}
