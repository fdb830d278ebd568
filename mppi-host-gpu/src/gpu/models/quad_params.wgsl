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
    goals: array<f32, 27>,
}

fn quad_goal(j: u32) -> vec3<f32> {
    return vec3<f32>(params.goals[3u * j], params.goals[3u * j + 1u], params.goals[3u * j + 2u]);
}
