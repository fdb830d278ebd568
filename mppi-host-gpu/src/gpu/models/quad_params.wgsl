struct Params {
    mass: f32,
    arm_length: f32,
    ixx: f32,
    iyy: f32,
    izz: f32,
    motor_gain: f32,
    thrust_constant: f32,
    moment_constant: f32,
    gravity: f32,
    w_horizontal: f32,
    w_altitude: f32,
    w_yaw: f32,
    w_velocity: f32,
    w_obstacle: f32,
    obstacle_scale: f32,
    w_crash: f32,
    vehicle_radius: f32,
    ground_height: f32,
    separation_weight: f32,
    separation_distance: f32,
    control_offset: f32,
    start_time: f32,
    clock_dt: f32,
    goals: array<f32, 27>,
}

fn quad_goal(j: u32) -> vec3<f32> {
    return vec3<f32>(params.goals[3u * j], params.goals[3u * j + 1u], params.goals[3u * j + 2u]);
}

// Steps taken by this invocation's vehicle (or team): the engine calls the `*_terminated`
// functions on the initial state and then right after every step, so this dates the state they
// see (the core's terminated / terminated_at(x, i)).
var<private> quad_steps: u32 = 0u;

// Seconds from the obstacle field's reference time to the scene time of the state reached after
// `steps` steps: (start_time - field time) + steps * clock_dt, the first term exactly zero when
// the field is dated at the rollouts' start (as mppi-sim re-buckets it before each replan).
fn quad_elapsed(steps: u32) -> f32 {
    return (params.start_time - obstacle_time()) + f32(steps) * params.clock_dt;
}
