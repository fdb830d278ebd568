//! What a model gives the GPU engine: its WGSL dynamics and cost, and their parameters.

/// A model the GPU engine can roll out: `NX` states, `NU` controls.
///
/// The WGSL of [`wgsl`](GpuModel::wgsl) must define
///
/// ```text
/// struct Params { ... }            // mirrors Self::Params field for field (f32/u32 only)
/// fn model_step(x: ptr<function, array<f32, NX>>, v: array<f32, NU>, t: f32, dt: f32)
///                                  // x <- one Euler step of x under the perturbed control v
/// fn model_running(x: ptr<function, array<f32, NX>>, step: u32) -> f32   // q(x_{i+1}), per second
/// fn model_terminal(x: ptr<function, array<f32, NX>>) -> f32             // phi(x_N)
/// fn model_terminated(x: ptr<function, array<f32, NX>>, steps: u32) -> bool // crash: freeze
/// ```
///
/// The engine calls `model_terminated` on the initial state (`steps = 0`) and then right after
/// every `model_step` until it holds, with the steps taken (the core's `terminated` and
/// `terminated_at(x, i)`, `steps = i + 1`), so a crash test that depends on time (moving
/// obstacles) can date the state; `model_running` gets the step index.
///
/// It may read `params: Params` and `grid: array<f32>` (the [`grid`](GpuModel::grid) data;
/// e.g. an obstacle or cost map), and the constants `NX`, `NU`, `N`. Names starting with
/// `model_`, `vehicle_`, `team_` and the model's own helpers are free; the engine's own
/// identifiers (`inb`, `costs`, `dus`, `work`, `fin`, `rollout`, `reduce_*`, `apply`, `pcg_*`,
/// `normal*`, `CFG_*`, `OFF_*`, `W_*`) are reserved. See `docs/gpu.md` for a worked example.
pub trait GpuModel<const NX: usize, const NU: usize> {
    /// The parameter block uploaded to `params`: `#[repr(C)]`, only `f32`/`u32` fields (so the
    /// WGSL storage layout is the Rust layout).
    type Params: bytemuck::Pod;

    /// A short name, for labels and error messages.
    fn name(&self) -> &str;

    /// The model's WGSL (see the trait docs for what it defines).
    fn wgsl(&self) -> String;

    /// The current parameter block.
    fn params(&self) -> Self::Params;

    /// Extra read-only data for the WGSL's `grid` array (empty: none).
    fn grid(&self) -> Vec<f32> {
        Vec::new()
    }

    /// The per-vehicle layout, for models whose vehicles can each get their own invocation
    /// (Sec. V.A's block per rollout). `None`: only one invocation per rollout.
    fn vehicles(&self) -> Option<VehicleBlock> {
        None
    }
}

/// A model made of `vehicles` identical blocks of `nxv` states and `nuv` controls, stacked
/// (`NX = vehicles * nxv`, `NU = vehicles * nuv`), coupled only through the cost (Sec. IV).
///
/// Its `wgsl` (used instead of the model's in per-vehicle mode) defines
///
/// ```text
/// fn vehicle_index(j: u32, s: u32) -> u32   // where vehicle j's state s sits in the stacked x
/// fn vehicle_step(x: ptr<function, array<f32, NXV>>, v: array<f32, NUV>, t: f32, dt: f32)
/// fn vehicle_running(j: u32, x: ptr<function, array<f32, NXV>>, step: u32) -> f32
/// fn vehicle_terminal(j: u32, x: ptr<function, array<f32, NXV>>) -> f32
/// fn vehicle_terminated(j: u32, x: ptr<function, array<f32, NXV>>, steps: u32) -> bool
/// ```
///
/// where `vehicle_running` is vehicle `j`'s share of `q` (the team's `q` is the sum of the
/// shares, in vehicle order) and it and `vehicle_terminated` may call
/// `team_position(l: u32) -> vec3<f32>`, the first three states of vehicle `l` after this step
/// (the engine provides it from workgroup memory). The team is frozen as soon as any vehicle's
/// `vehicle_terminated` holds; like `model_terminated`, it is called on the initial state
/// (`steps = 0`) and then right after every `vehicle_step` while the team is not frozen, with
/// the steps taken. [`WgslPlant::team`](crate::gpu::WgslPlant::team) generates all of it from a
/// [`TeamPlant`](mppi_core::plant::TeamPlant).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VehicleBlock {
    /// Number of vehicles `M`.
    pub vehicles: usize,
    /// States per vehicle.
    pub nxv: usize,
    /// Controls per vehicle (must be even: each vehicle reads whole Box-Muller pairs).
    pub nuv: usize,
    /// The per-vehicle WGSL.
    pub wgsl: String,
}
