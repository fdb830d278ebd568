//! Each vehicle's share of a team plant's rollout cost, and the update per vehicle
//! ([`update::groups`](crate::update::groups)) on one scalar: the heap-free reference of what
//! the SIMD CPU engine records in its rollout loop.
//!
//! Vehicle `g`'s share of step `i` is
//!
//! ```text
//! c_{g,i} = dt * [ q_g(x_{i+1}) + (1 - 1/nu)/2 du_g^T R_g du_g + u_g^T R_g du_g + 1/2 u_g^T R_g u_g ]
//!           + (w / dt) |v_{g,i} - v_{g,i-1}|^2  +  dt (du_g^T R_g du_g - m_{g,i}) / (2 nu)
//! ```
//!
//! with `q_g` its [`TeamPlant::vehicle_running`], `u_g, du_g, v_g` its channels and `R_g` its
//! diagonal block of `R`: the terms of [`rollout`](crate::rollout)'s step cost, each over one
//! vehicle's block. Its cost-to-go adds [`TeamPlant::vehicle_terminal`]. Where `Sigma_u` is block
//! diagonal over the vehicles ([`check_groups`]) the shares sum to the team's cost-to-go, to
//! rounding.

use nalgebra::{SMatrix, SVector};

use super::{Parameters, PlantModel, TeamPlant, team_positions, vehicle_state};
use crate::likelihood::control_terms;
use crate::noise::{NoiseSource, PerturbationStream, SeededNoise};
use crate::rollout::KahanSum;
use crate::scalar::fixed;
use crate::update::groups::{check_groups, group_temperatures, update_from_group_costs};
use crate::{Config, Cost, Dynamics, ParamError, Plan, Real, UpdateStatus};

/// Checks that team plant `P` and `config` split into `G` vehicles of `NUV` controls for the
/// update per vehicle: [`check_groups`], and `P` has `G` vehicles.
///
/// # Errors
/// [`ParamError::GroupLayout`] for the layout or the plant's vehicle count,
/// [`ParamError::NotBlockDiagonal`] when `Sigma_u` couples two vehicles.
pub fn check_team<
    P,
    T,
    const NX: usize,
    const NU: usize,
    const NXV: usize,
    const NUV: usize,
    const G: usize,
>(
    config: &Config<T, NU>,
) -> Result<(), ParamError>
where
    P: TeamPlant<NX, NU, NXV, NUV>,
    T: Real,
{
    check_groups::<T, NU, NUV, G>(config)?;
    if P::VEHICLES != G {
        return Err(ParamError::GroupLayout {
            channels: NU,
            groups: G,
            width: NUV,
        });
    }
    Ok(())
}

/// Simulates rollout `k` of `iteration` as [`simulate_with`](crate::rollout::simulate_with)
/// does (the same states, the same clamped perturbations, written to `du`), and writes vehicle
/// `g`'s cost-to-go to `rows[g]` (`rows[g][0]` its total). Returns the sum of the vehicles'
/// totals, the team's `S~_0` to rounding.
///
/// Only the first `min(G, VEHICLES)` rows are written; run [`check_team`] on `config` first
/// (the shares do not sum to the team's cost when `R` couples two vehicles).
///
/// # Errors
/// Only when `noise` has no normals for rollout `k`.
#[allow(clippy::too_many_arguments)]
pub fn simulate_shares<
    P,
    T,
    S,
    const NX: usize,
    const NU: usize,
    const NXV: usize,
    const NUV: usize,
    const G: usize,
    const N: usize,
>(
    model: &PlantModel<P>,
    config: &Config<T, NU>,
    noise: &S,
    x0: &SVector<T, NX>,
    t0: T,
    plan: &Plan<T, NU, N>,
    iteration: u64,
    k: u32,
    du: &mut [SVector<T, NU>; N],
    rows: &mut [[T; N]; G],
) -> Result<T, S::Error>
where
    P: TeamPlant<NX, NU, NXV, NUV>,
    T: Real,
    S: NoiseSource<T, NU> + ?Sized,
{
    let plant = &model.0;
    let p = plant.params().lift(|_, v| T::c(v));
    let env = plant.env();
    let dt = config.params().dt;
    let r = config.control_weight();
    let blocks: [SMatrix<T, NUV, NUV>; G] = core::array::from_fn(|g| {
        SMatrix::from_fn(|a, b| {
            r.get((g * NUV + a, g * NUV + b))
                .copied()
                .unwrap_or(T::zero())
        })
    });
    let coeff = config.exploration_coeff();
    let rate = config.rate_coeff();
    let colored = config.colored();
    let normals = noise.normals(config.params().seed, iteration, k)?;
    let mut stream = PerturbationStream::from_normals(config, normals);
    let mut x = *x0;
    let mut frozen = model.terminated(&x);
    let mut t = t0;
    let mut team = [[T::zero(); 3]; G];
    let mut previous: Option<(SVector<T, NU>, SVector<T, NU>)> = None;
    for (i, (u, d_out)) in plan.iter().zip(du.iter_mut()).enumerate() {
        let d = stream.next_clamped(u);
        if !frozen {
            x = model.step(&x, &(u + d), t, dt);
            frozen = model.terminated_at(&x, i);
        }
        *d_out = d;
        let [xa] = x.data.0;
        team_positions::<P, T, NX, NU, NXV, NUV>(&xa, &mut team);
        let step = T::of_usize(i);
        for (g, (row, rg)) in rows.iter_mut().zip(blocks.iter()).enumerate() {
            let xv = vehicle_state::<P, T, NX, NU, NXV, NUV>(&xa, g);
            let q = P::vehicle_running(&p, env, T::of_usize(g), &xv, &team, step);
            let ug = own::<T, NU, NUV>(u, g);
            let dg = own::<T, NU, NUV>(&d, g);
            let mut c = dt * (q + control_terms(&ug, &dg, rg, coeff));
            if let Some((pv, pd)) = &previous {
                if rate != T::zero() {
                    c += rate * (ug + dg - own::<T, NU, NUV>(pv, g)).norm_squared();
                }
                if colored.ou().a() != T::zero() {
                    c += dt * colored.correction(&dg, Some(&own::<T, NU, NUV>(pd, g)), rg);
                }
            }
            if let Some(slot) = row.get_mut(i) {
                *slot = c;
            }
        }
        previous = Some((u + d, d));
        t += dt;
    }
    let [xa] = x.data.0;
    let mut total = T::zero();
    for (g, row) in rows.iter_mut().enumerate().take(P::VEHICLES) {
        let xv = vehicle_state::<P, T, NX, NU, NXV, NUV>(&xa, g);
        let mut acc = KahanSum::new(P::vehicle_terminal(&p, env, T::of_usize(g), &xv));
        for c in row.iter_mut().rev() {
            acc.add(*c);
            *c = acc.value();
        }
        total += acc.value();
    }
    Ok(total)
}

/// Vehicle `g`'s `W` channels of `v`.
#[inline]
fn own<T: Real, const NU: usize, const W: usize>(v: &SVector<T, NU>, g: usize) -> SVector<T, W> {
    SVector::<T, W>::from_fn(|c, _| v.get(g * W + c).copied().unwrap_or(T::zero()))
}

/// One iteration of the update per vehicle on one scalar, with the seeded noise: every rollout's
/// shares ([`simulate_shares`], rollout `k`'s into `rows[k]`), each vehicle's temperature
/// ([`group_temperatures`], `scratch` holding one vehicle's totals), and the update of each
/// vehicle's channels from its own costs ([`update_from_group_costs`]). Heap-free: `rows` and
/// `scratch` are the caller's, at least `K` long (`scratch` only read under an adaptive
/// temperature).
///
/// # Errors
/// [`ParamError::GroupLayout`] unless the plant has `G` vehicles of `NUV` controls (`G NUV =
/// NU`); [`ParamError::NotBlockDiagonal`] when `Sigma_u` couples two vehicles;
/// [`ParamError::CountOutOfRange`] on `rollouts` when `K` exceeds what `rows` (or, with an
/// adaptive temperature, `scratch`) holds.
#[allow(clippy::too_many_arguments)]
pub fn improve_groups<
    P,
    T,
    const NX: usize,
    const NU: usize,
    const NXV: usize,
    const NUV: usize,
    const G: usize,
    const N: usize,
>(
    model: &PlantModel<P>,
    config: &Config<T, NU>,
    x0: &SVector<T, NX>,
    t0: T,
    plan: &mut Plan<T, NU, N>,
    iteration: u64,
    rows: &mut [[[T; N]; G]],
    scratch: &mut [T],
) -> Result<UpdateStatus<T>, ParamError>
where
    P: TeamPlant<NX, NU, NXV, NUV>,
    T: Real,
{
    check_team::<P, T, NX, NU, NXV, NUV, G>(config)?;
    let k = config.rollouts() as usize;
    let room = if config.ess_target().is_some() {
        rows.len().min(scratch.len())
    } else {
        rows.len()
    };
    let Some(rows) = rows.get_mut(..k).filter(|_| k <= room) else {
        return Err(ParamError::CountOutOfRange {
            field: "rollouts",
            value: k as u64,
            min: 1,
            max: room as u64,
        });
    };
    let mut du = [fixed::zeros::<T, NU, 1>(); N];
    for (j, row) in rows.iter_mut().enumerate() {
        let sampled = simulate_shares::<P, T, _, NX, NU, NXV, NUV, G, N>(
            model,
            config,
            &SeededNoise,
            x0,
            t0,
            plan,
            iteration,
            j as u32,
            &mut du,
            row,
        );
        if let Err(never) = sampled {
            match never {}
        }
    }
    let temperatures = group_temperatures(config, rows, scratch);
    match update_from_group_costs::<T, _, NU, NUV, N, G>(
        config,
        &SeededNoise,
        plan,
        iteration,
        rows,
        temperatures,
    ) {
        Ok(status) => Ok(status),
        Err(never) => match never {},
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests;
