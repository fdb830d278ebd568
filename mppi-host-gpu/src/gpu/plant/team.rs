//! A [`TeamPlant`]'s per-vehicle WGSL: the functions of the GPU engine's per-vehicle launch
//! ([`VehicleBlock`]), generated from the plant's `vehicle_*` functions as [`generate`] does
//! the whole team's.
//!
//! The vehicle index is the input `f32(j)` and the other vehicles' positions are
//! `team_position(l)` (the engine's, from workgroup memory), read once per vehicle at the top of
//! the functions that may use them, so every vehicle of a rollout runs the same instructions.

use std::fmt::Write as _;

use mppi_core::plant::{PlantParams, TeamPlant};

use super::{GpuError, VehicleBlock, Wgsl};
use super::{
    WgslPlant, checked, generate, header, lifted_params, record, write_function, write_step,
};

/// The WGSL of [`VehicleBlock`]'s contract for team plant `P`.
fn generate_vehicles<P, const NX: usize, const NU: usize, const NXV: usize, const NUV: usize>(
    params: &P::Params,
    env: &P::Env,
) -> Result<String, String>
where
    P: TeamPlant<NX, NU, NXV, NUV>,
{
    let m = P::VEHICLES;
    let lead = P::LEADING;
    if m == 0 || m * NXV != NX || m * NUV != NU || lead > NXV || NXV < 3 {
        return Err(format!(
            "a team of {m} vehicles of {NXV} states ({lead} leading) and {NUV} controls is not \
             {NX} states and {NU} controls, with a position in each vehicle's first three"
        ));
    }
    let recorded = record(|| {
        let (p, missing) = lifted_params::<P>(params);
        let x: [Wgsl; NXV] = core::array::from_fn(|i| Wgsl::input(format!("(*x)[{i}]")));
        let v: [Wgsl; NUV] = core::array::from_fn(|i| Wgsl::input(format!("v[{i}]")));
        let (t, dt) = (Wgsl::input("t".into()), Wgsl::input("dt".into()));
        let j = Wgsl::input("f32(j)".into());
        let team: Vec<[Wgsl; 3]> = (0..m)
            .map(|l| ["x", "y", "z"].map(|a| Wgsl::input(format!("team_p{l}.{a}"))))
            .collect();
        let step = Wgsl::input("f32(step)".into());
        let steps = Wgsl::input("f32(steps)".into());
        let next = P::vehicle_step(&p, &x, &v, t, dt);
        let running = P::vehicle_running(&p, env, j, &x, &team, step);
        let terminal = P::vehicle_terminal(&p, env, j, &x);
        let terminated =
            P::CAN_TERMINATE.then(|| P::vehicle_terminated(&p, env, j, &x, &team, steps));
        (missing, x, next, running, terminal, terminated)
    });
    let ((missing, x, next, running, terminal, terminated), arena) = recorded?;
    let nodes = &checked(missing, &arena)?.nodes;
    let mut src = header::<P>();
    let _ = writeln!(
        src,
        "// Where vehicle j's state s sits in the team's (mppi_core::plant::team_state_index).\n\
         fn vehicle_index(j: u32, s: u32) -> u32 {{\n    \
         if (s < {lead}u) {{\n        return {lead}u * j + s;\n    }}\n    \
         return {}u + {}u * j + (s - {lead}u);\n}}\n",
        lead * m,
        NXV - lead
    );
    write_step(
        nodes,
        "fn vehicle_step(x: ptr<function, array<f32, NXV>>, v: array<f32, NUV>, t: f32, dt: f32)",
        &x,
        &next,
        &mut src,
    )?;
    // Each vehicle's position read once from the engine's workgroup memory (one load, not one
    // per axis); the unused ones are dropped by the compiler.
    let positions: String = (0..m)
        .map(|l| format!("\n    let team_p{l} = team_position({l}u);"))
        .collect();
    write_function(
        nodes,
        &format!(
            "fn vehicle_running(j: u32, x: ptr<function, array<f32, NXV>>, step: u32) -> f32 {{{positions}"
        ),
        Some(running.0),
        &mut src,
    )?;
    write_function(
        nodes,
        "fn vehicle_terminal(j: u32, x: ptr<function, array<f32, NXV>>) -> f32 {",
        Some(terminal.0),
        &mut src,
    )?;
    write_function(
        nodes,
        &format!(
            "fn vehicle_terminated(j: u32, x: ptr<function, array<f32, NXV>>, steps: u32) -> bool {{{positions}"
        ),
        terminated.map(|m| m.0),
        &mut src,
    )?;
    Ok(src)
}

impl<P: PlantParams> WgslPlant<P> {
    /// Generates team plant `plant`'s WGSL twice: the whole team per rollout (as
    /// [`new`](WgslPlant::new)) and its vehicles' functions for the per-vehicle launch
    /// ([`GpuModel::vehicles`](crate::gpu::GpuModel::vehicles), Sec. V.A). Fails as `new` does,
    /// or when the plant's vehicles do not make up its `NX` states and `NU` controls.
    pub fn team<const NX: usize, const NU: usize, const NXV: usize, const NUV: usize>(
        plant: P,
    ) -> Result<Self, GpuError>
    where
        P: TeamPlant<NX, NU, NXV, NUV>,
    {
        Self::check(&plant)?;
        let shader = |e: String| GpuError::Shader(format!("plant {}: {e}", P::NAME));
        let wgsl = generate::<P, NX, NU>(plant.params(), plant.env()).map_err(shader)?;
        let vehicle = generate_vehicles::<P, NX, NU, NXV, NUV>(plant.params(), plant.env())
            .map_err(shader)?;
        Ok(Self {
            plant,
            wgsl,
            vehicles: Some(VehicleBlock {
                vehicles: P::VEHICLES,
                nxv: NXV,
                nuv: NUV,
                wgsl: vehicle,
            }),
        })
    }
}
