//! MPC-DDP: the receding-horizon loop around [`Ilqr`], warm-started from the shifted solution.
//!
//! Each control tick (50 Hz in the paper's experiments) runs at most `settings.iterations`
//! iLQR iterations from the current state, applies `u_0`, and shifts the plan by one step
//! (`u_i <- u_{i+1}`, `u_{N-1} <- u_init`), exactly as MPPI's Algorithm 1, lines 16-19.

use nalgebra::{SMatrix, SVector};

use super::ilqr::{DdpError, DdpSettings, Ilqr, SolveReport};
use super::{DiffCost, DiffDynamics};
use crate::sim::{Controller, Tick};

/// What one control tick produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MpcOutput<const NU: usize> {
    /// The control to apply now (`u_0` of the improved plan, inside the bounds).
    pub control: SVector<f64, NU>,
    /// How the optimisation went.
    pub report: SolveReport,
}

/// A receding-horizon DDP controller for one model and cost.
#[derive(Clone, Debug)]
pub struct MpcDdp<const NX: usize, const NU: usize> {
    solver: Ilqr<NX, NU>,
    plan: Vec<SVector<f64, NU>>,
    u_init: SVector<f64, NU>,
}

impl<const NX: usize, const NU: usize> MpcDdp<NX, NU> {
    /// A controller with a plan of `horizon` copies of `u_init` (see [`Ilqr::new`] for the rest).
    pub fn new(
        settings: DdpSettings,
        dt: f64,
        horizon: usize,
        r: SMatrix<f64, NU, NU>,
        lo: SVector<f64, NU>,
        hi: SVector<f64, NU>,
        u_init: SVector<f64, NU>,
    ) -> Result<Self, DdpError> {
        let solver = Ilqr::new(settings, dt, horizon, r, lo, hi)?;
        let u_init = solver.clamp(&u_init);
        Ok(Self {
            solver,
            plan: vec![u_init; horizon],
            u_init,
        })
    }

    /// The current plan `u_0 .. u_{N-1}`.
    pub fn plan(&self) -> &[SVector<f64, NU>] {
        &self.plan
    }

    /// The predicted states of the last solve.
    pub fn predicted_states(&self) -> &[SVector<f64, NX>] {
        self.solver.states()
    }

    /// Replaces the plan (e.g. with a solve run to convergence before the loop starts).
    pub fn set_plan(&mut self, plan: &[SVector<f64, NU>]) -> Result<(), DdpError> {
        if plan.len() != self.plan.len() {
            return Err(DdpError::HorizonMismatch {
                expected: self.plan.len(),
                got: plan.len(),
            });
        }
        self.plan.copy_from_slice(plan);
        Ok(())
    }

    /// The solver (for its settings and bounds).
    pub fn solver(&self) -> &Ilqr<NX, NU> {
        &self.solver
    }

    /// One control tick from state `x0` at time `t0`: optimise, return `u_0`, shift the plan.
    pub fn step<D: DiffDynamics<NX, NU> + ?Sized, C: DiffCost<NX> + ?Sized>(
        &mut self,
        model: &D,
        cost: &C,
        x0: &SVector<f64, NX>,
        t0: f64,
    ) -> Result<MpcOutput<NU>, DdpError> {
        let report = self.solver.solve(model, cost, x0, t0, &mut self.plan)?;
        let control = self.plan.first().copied().unwrap_or(self.u_init);
        self.plan.rotate_left(1);
        if let Some(last) = self.plan.last_mut() {
            *last = self.u_init;
        }
        Ok(MpcOutput { control, report })
    }
}

/// MPC-DDP with its model and cost, behind the closed loop's [`Controller`]: each tick is one
/// [`MpcDdp::step`]. The fields are public so that a scenario's hook can date the cost (a moving
/// forest's clock) before each tick.
#[derive(Clone, Debug)]
pub struct DdpController<D, C, const NX: usize, const NU: usize> {
    /// The receding-horizon solver.
    pub mpc: MpcDdp<NX, NU>,
    /// The model it plans with.
    pub model: D,
    /// The cost it plans with.
    pub cost: C,
}

impl<D, C, const NX: usize, const NU: usize> Controller<NX, NU> for DdpController<D, C, NX, NU>
where
    D: DiffDynamics<NX, NU>,
    C: DiffCost<NX>,
{
    type Error = DdpError;

    fn period(&self) -> f64 {
        self.mpc.solver.dt()
    }

    fn tick(&mut self, x: &SVector<f64, NX>, t: f64) -> Result<Tick<NU>, DdpError> {
        let out = self.mpc.step(&self.model, &self.cost, x, t)?;
        Ok(Tick {
            control: out.control,
            status: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ddp::derivs::Generic;
    use crate::ddp::derivs::tests::{Toy, ToyCost};
    use mppi_core::Dynamics;

    #[test]
    fn warm_start_is_the_shifted_plan_and_the_loop_lowers_the_cost() {
        let lo = SVector::<f64, 2>::repeat(-3.0);
        let hi = SVector::<f64, 2>::repeat(3.0);
        let r = SMatrix::<f64, 2, 2>::identity() * 0.05;
        let dt = 0.02;
        let mut mpc =
            MpcDdp::<4, 2>::new(DdpSettings::default(), dt, 25, r, lo, hi, SVector::zeros())
                .unwrap();
        let mut x = SVector::<f64, 4>::new(0.5, 0.3, 0.0, 0.0);
        let first = mpc.step(&Generic(Toy), &Generic(ToyCost), &x, 0.0).unwrap();
        let plan_after = mpc.plan().to_vec();
        assert_eq!(plan_after[24], SVector::<f64, 2>::zeros());
        x = Dynamics::<f64, 4, 2>::step(&Toy, &x, &first.control, 0.0, dt);
        let second = mpc.step(&Generic(Toy), &Generic(ToyCost), &x, dt).unwrap();
        // The warm start handed to the second solve is the shifted plan (cost evaluated there).
        let mut probe = mpc.solver().clone();
        let warm_cost = probe.cost(&Generic(Toy), &Generic(ToyCost), &x, dt, &plan_after);
        assert!((second.report.initial_cost - warm_cost).abs() < 1e-9 * (1.0 + warm_cost));
        assert!(second.report.cost <= second.report.initial_cost);
        assert!(first.control.iter().all(|u| u.abs() <= 3.0));
        let _ = &mut probe;
    }

    #[test]
    fn the_closed_loop_drives_mpc_ddp_like_a_hand_written_loop() {
        use crate::integrate::rk4;
        use crate::sim::{Monitor, SimSettings, run_episode};

        struct Distance;
        impl Monitor<4> for Distance {
            fn cost(&self, x: &SVector<f64, 4>, _t: f64) -> f64 {
                x.norm_squared()
            }
        }
        let (lo, hi) = (SVector::repeat(-3.0), SVector::repeat(3.0));
        let r = SMatrix::<f64, 2, 2>::identity() * 0.05;
        let dt = 0.02;
        let new =
            || MpcDdp::<4, 2>::new(DdpSettings::default(), dt, 25, r, lo, hi, SVector::zeros());
        let x0 = SVector::<f64, 4>::new(0.5, 0.3, 0.0, 0.0);

        let mut mpc = new().unwrap();
        let (mut x, mut states, mut controls) = (x0, vec![x0], Vec::new());
        for k in 0..10 {
            let t = k as f64 * dt;
            let u = mpc
                .step(&Generic(Toy), &Generic(ToyCost), &x, t)
                .unwrap()
                .control;
            x = rk4(&Toy, &x, &u, t, dt, 3);
            states.push(x);
            controls.push(u);
        }

        let mut controller = DdpController {
            mpc: new().unwrap(),
            model: Generic(Toy),
            cost: Generic(ToyCost),
        };
        assert_eq!(controller.period(), dt);
        let settings = SimSettings {
            duration: 10.0 * dt,
            substeps: 3,
            ..SimSettings::default()
        };
        let ep = run_episode(
            &Toy,
            &mut controller,
            &Distance,
            &x0,
            &settings,
            |_, _, _| {},
        )
        .unwrap();
        assert_eq!(ep.states, states);
        assert_eq!(ep.controls, controls);
        assert_eq!(controller.mpc.plan(), mpc.plan(), "the same shifted plan");
        // No weighting: NaN in the record, no degenerate update, nothing in the means.
        assert!(
            ep.effective_samples
                .iter()
                .chain(&ep.temperatures)
                .all(|v| v.is_nan())
        );
        assert_eq!(ep.metrics.degenerate_updates, 0);
        assert_eq!(ep.metrics.mean_effective_samples, 0.0);
        assert!(ep.metrics.total_cost > 0.0 && ep.metrics.total_cost.is_finite());
    }
}
