//! Typed errors of the core. Setup errors are `Err`; how an update ended is a status
//! ([`UpdateStatus`](crate::update::UpdateStatus)), not an error.

use core::fmt;

/// A parameter that failed validation, naming the field and the allowed range.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ParamError {
    /// A scalar field is outside its allowed range (NaN is outside every range).
    OutOfRange {
        /// The field's name, as in [`MppiParams`](crate::params::MppiParams).
        field: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range, in words.
        allowed: &'static str,
    },
    /// A count is outside its allowed range.
    CountOutOfRange {
        /// The field's name.
        field: &'static str,
        /// The value given.
        value: u64,
        /// The smallest allowed value.
        min: u64,
        /// The largest allowed value.
        max: u64,
    },
    /// A matrix that must be symmetric positive definite is not (or is not finite).
    NotSpd {
        /// The field's name.
        field: &'static str,
    },
    /// `u_min[channel] > u_max[channel]`, or a bound is NaN.
    BoundsOrder {
        /// The control channel.
        channel: usize,
    },
    /// `u_init[channel]` is not finite or lies outside `[u_min, u_max]`.
    OutsideBounds {
        /// The field's name.
        field: &'static str,
        /// The control channel.
        channel: usize,
    },
    /// `R`, `lambda` and `Sigma_u` disagree: the path-integral condition `R = lambda Sigma_u^{-1}`
    /// does not hold within the stated relative tolerance.
    Inconsistent {
        /// The largest relative deviation found.
        deviation: f64,
    },
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::OutOfRange {
                field,
                value,
                allowed,
            } => write!(
                f,
                "{field} = {value} is outside the allowed range {allowed}"
            ),
            Self::CountOutOfRange {
                field,
                value,
                min,
                max,
            } => write!(
                f,
                "{field} = {value} is outside the allowed range [{min}, {max}]"
            ),
            Self::NotSpd { field } => write!(
                f,
                "{field} must be finite, symmetric and positive definite (its Cholesky factorisation failed)"
            ),
            Self::BoundsOrder { channel } => write!(
                f,
                "u_min[{channel}] must be <= u_max[{channel}] and neither may be NaN"
            ),
            Self::OutsideBounds { field, channel } => write!(
                f,
                "{field}[{channel}] must be finite and inside [u_min[{channel}], u_max[{channel}]]"
            ),
            Self::Inconsistent { deviation } => write!(
                f,
                "R, lambda and Sigma_u disagree: R = lambda * Sigma_u^-1 is off by a relative {deviation:e}"
            ),
        }
    }
}

impl core::error::Error for ParamError {}

/// An error of the general likelihood-ratio terms (Theorem 1) or the update of Eq. (32).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum LikelihoodError {
    /// `Sigma = B_c B_c^T` is not symmetric positive definite (or not finite).
    SigmaNotSpd,
    /// The exploration matrix `A` is singular or not finite.
    SingularA,
    /// `G_c R^{-1} G_c^T` is singular: `G_c` lacks full row rank (Eq. 18), or `R` is not SPD.
    SingularGcal,
    /// The model's `ACTUATED_START` does not match the size `NC` asked for (`NX - NC`).
    PartitionMismatch {
        /// `Dynamics::ACTUATED_START`.
        actuated_start: usize,
        /// The expected value `NX - NC`.
        expected: usize,
    },
}

impl fmt::Display for LikelihoodError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::SigmaNotSpd => {
                f.write_str("Sigma = B_c B_c^T is not symmetric positive definite")
            }
            Self::SingularA => f.write_str("the exploration matrix A is singular"),
            Self::SingularGcal => f.write_str(
                "G_c R^-1 G_c^T is singular (G_c must have full row rank, R must be SPD)",
            ),
            Self::PartitionMismatch {
                actuated_start,
                expected,
            } => write!(
                f,
                "the model's ACTUATED_START is {actuated_start}, but NX - NC = {expected}"
            ),
        }
    }
}

impl core::error::Error for LikelihoodError {}

/// A rollout result handed to the split (offloaded) API that cannot be used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum FeedError {
    /// The rollout index is not below the number of rollouts `K`.
    RolloutIndex {
        /// The index given.
        index: u32,
        /// The number of rollouts.
        rollouts: u32,
    },
    /// The result belongs to another iteration than the one in progress (late or stale).
    StaleIteration {
        /// The iteration the result was computed for.
        got: u64,
        /// The iteration in progress.
        expected: u64,
    },
    /// A per-step cost-to-go profile was given while the weighting is by total cost, or the
    /// reverse.
    WrongWeighting,
}

impl fmt::Display for FeedError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::RolloutIndex { index, rollouts } => {
                write!(f, "rollout index {index} is not below the rollout count {rollouts}")
            }
            Self::StaleIteration { got, expected } => write!(
                f,
                "result for iteration {got} arrived while iteration {expected} is in progress"
            ),
            Self::WrongWeighting => f.write_str(
                "cost-to-go profiles go with Weighting::CostToGo, total costs with Weighting::Total",
            ),
        }
    }
}

impl core::error::Error for FeedError {}
