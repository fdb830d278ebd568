//! MPC with differential dynamic programming: the paper's baseline (Sec. VI).
//!
//! - [`Ad`]: forward-mode dual numbers (`num-dual`) that satisfy [`mppi_core::Real`], so every
//!   model and cost written over `T: Real` is differentiated exactly as written.
//! - [`derivs`]: step Jacobians and cost Hessians from those duals, and central differences.
//! - [`boxqp`]: the box-constrained QP that bounds the controls inside the backward pass.
//! - [`ilqr`]: iLQR (first-order dynamics, exact second-order costs) with Levenberg-Marquardt
//!   regularisation of `Q_uu` and a backtracking line search.
//! - [`mpc`]: the receding-horizon wrapper with the shifted warm start.

mod ad;
pub mod boxqp;
pub mod derivs;
pub mod forest;
pub mod ilqr;
mod models;
pub mod mpc;

pub use ad::Ad;
pub use derivs::{DiffCost, DiffDynamics, Generic, Rescale};
pub use ilqr::{DdpError, DdpSettings, Ilqr, SolveReport};
pub use mpc::{DdpController, MpcDdp};
