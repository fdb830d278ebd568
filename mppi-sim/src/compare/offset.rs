//! [`Offset`]: a model whose control is measured from a trim `u_0` (`u_model = u + u_0`).
//!
//! The control cost of both controllers is `1/2 u^T R u` on the model's control. For the
//! quadrotors, whose controls are absolute rotor speeds near 3168 rpm, that cost pulls the
//! rotors toward zero with a force comparable to the altitude cost, so in the forest and team
//! experiments the control is the rotor-speed *deviation from hover* and the cost penalises that
//! deviation. The dynamics are unchanged.

use mppi_core::Dynamics;
use nalgebra::{SMatrix, SVector};

use crate::ddp::DiffDynamics;
use crate::ddp::derivs::StepJacobian;

/// `model` driven by `u + trim`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Offset<D, const NU: usize> {
    /// The model.
    pub model: D,
    /// The trim control added to every command.
    pub trim: SVector<f64, NU>,
}

impl<D: Dynamics<f64, NX, NU>, const NX: usize, const NU: usize> Dynamics<f64, NX, NU>
    for Offset<D, NU>
{
    const ACTUATED_START: usize = D::ACTUATED_START;
    fn drift(&self, x: &SVector<f64, NX>, t: f64) -> SVector<f64, NX> {
        self.model.drift(x, t) + self.model.control_effect(x, &self.trim, t)
    }
    fn control_matrix(&self, x: &SVector<f64, NX>, t: f64) -> SMatrix<f64, NX, NU> {
        self.model.control_matrix(x, t)
    }
    fn control_effect(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        t: f64,
    ) -> SVector<f64, NX> {
        self.model.control_effect(x, u, t)
    }
    fn vector_field(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, t: f64) -> SVector<f64, NX> {
        self.model.vector_field(x, &(u + self.trim), t)
    }
    fn step(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        t: f64,
        dt: f64,
    ) -> SVector<f64, NX> {
        self.model.step(x, &(u + self.trim), t, dt)
    }
}

impl<D: DiffDynamics<NX, NU>, const NX: usize, const NU: usize> DiffDynamics<NX, NU>
    for Offset<D, NU>
{
    fn linearize(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        t: f64,
        dt: f64,
    ) -> StepJacobian<NX, NU> {
        self.model.linearize(x, &(u + self.trim), t, dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::models::quadrotor::Quadrotor;

    #[test]
    fn offset_model_is_the_model_at_the_shifted_control() {
        let q = Quadrotor::<f64>::default();
        let o = Offset {
            model: q,
            trim: q.hover_control(),
        };
        let x = q.hover_state(0.0, 0.0, 2.0);
        let du = SVector::<f64, 4>::new(30.0, -10.0, 5.0, 0.0);
        let a = o.step(&x, &du, 0.0, 0.02);
        let b = q.step(&x, &(du + q.hover_control()), 0.0, 0.02);
        assert!((a - b).amax() < 1e-9);
        assert!(
            (o.vector_field(&x, &du, 0.0) - q.vector_field(&x, &(du + q.hover_control()), 0.0))
                .amax()
                < 1e-6
        );
        // Hover is the zero control.
        assert!(o.vector_field(&x, &SVector::zeros(), 0.0).amax() < 1e-9);
        let l = o.linearize(&x, &du, 0.0, 0.02);
        assert_eq!(l.next, a);
    }
}
