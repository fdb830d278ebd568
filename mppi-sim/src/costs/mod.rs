//! The state costs `q(x)` of Sec. VI, per unit time (the controller multiplies by `dt`).

pub mod cartpole;
pub mod quadrotor;
pub mod racecar;
pub mod team;
