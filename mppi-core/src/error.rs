//! Typed errors of the core. Setup errors are `Err`; how an update ended is a status
//! ([`UpdateStatus`](crate::update::UpdateStatus)), not an error.

use core::fmt;

/// Writes an `f64` with six significant digits (`-1.5e-4`, `2000`, `NaN`, `inf`) without core's
/// float formatting, whose digit-generation code keeps panic paths that the link-time no-panic
/// proof would reject.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Sig6(pub f64);

impl fmt::Display for Sig6 {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if v.is_nan() {
            return f.write_str("NaN");
        }
        if v < 0.0 {
            f.write_str("-")?;
        }
        let a = libm::fabs(v);
        if a == f64::INFINITY {
            return f.write_str("inf");
        }
        if a == 0.0 {
            return f.write_str("0");
        }
        let mut e = libm::floor(libm::log10(a)) as i32;
        let mut digits = libm::round(a / libm::pow(10.0, f64::from(e - 5))) as u64;
        if digits >= 1_000_000 {
            digits /= 10;
            e += 1;
        }
        if (0..6).contains(&e) {
            // Plain notation: integer part, then the remaining significant digits.
            // `max(1)` lets the optimiser see that the division cannot trap.
            let scale = 10u64.pow(5 - e as u32).max(1);
            let (int, mut frac, mut width) = (digits / scale, digits % scale, 5 - e as u32);
            write!(f, "{int}")?;
            while width > 0 && frac % 10 == 0 {
                frac /= 10;
                width -= 1;
            }
            if width > 0 {
                f.write_str(".")?;
                write_padded(f, frac, width)?;
            }
            return Ok(());
        }
        let (int, mut frac, mut width) = (digits / 100_000, digits % 100_000, 5u32);
        while width > 0 && frac % 10 == 0 {
            frac /= 10;
            width -= 1;
        }
        write!(f, "{int}")?;
        if width > 0 {
            f.write_str(".")?;
            write_padded(f, frac, width)?;
        }
        write!(f, "e{e}")
    }
}

/// `v` in exactly `width` digits, zero-padded on the left.
fn write_padded(f: &mut fmt::Formatter<'_>, v: u64, width: u32) -> fmt::Result {
    let mut p = 10u64.pow(width.saturating_sub(1)).max(1);
    while p > 1 && v < p {
        f.write_str("0")?;
        p /= 10;
    }
    write!(f, "{v}")
}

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
    /// The control channels do not split into `groups` groups of `width` (weights per group).
    GroupLayout {
        /// The control channels `NU`.
        channels: usize,
        /// The groups asked for.
        groups: usize,
        /// The channels each group owns.
        width: usize,
    },
    /// A matrix couples two groups' channels where weights per group need it block diagonal.
    NotBlockDiagonal {
        /// The field's name.
        field: &'static str,
        /// The entry's row.
        row: usize,
        /// The entry's column.
        col: usize,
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
                "{field} = {} is outside the allowed range {allowed}",
                Sig6(value)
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
                "R, lambda and Sigma_u disagree: R = lambda * Sigma_u^-1 is off by a relative {}",
                Sig6(deviation)
            ),
            Self::GroupLayout {
                channels,
                groups,
                width,
            } => write!(
                f,
                "weights per group need the {channels} control channels to split into {groups} groups of {width} (groups must be at least 1)"
            ),
            Self::NotBlockDiagonal { field, row, col } => write!(
                f,
                "{field}[{row}][{col}] must be 0: it couples two groups' channels, and weights per group need {field} block diagonal over the groups"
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
    /// The noise source has no normals for this rollout.
    Noise(NoiseError),
    /// Rollout `index` was already fed in this iteration (refused by
    /// [`Mppi::feed_total_once`](crate::Mppi::feed_total_once)): nothing is accumulated twice.
    Duplicate {
        /// The index fed again.
        index: u32,
    },
    /// The [`FeedSet`](crate::controller::FeedSet) holds fewer indices than `K`.
    FeedSetTooSmall {
        /// The number of rollouts.
        rollouts: u32,
        /// The indices the set can hold.
        capacity: usize,
    },
    /// [`Mppi::temper`](crate::Mppi::temper) was called after rollouts were fed: the
    /// temperature of an iteration is set before its first rollout.
    TemperAfterFeed {
        /// The rollouts already fed.
        fed: u32,
    },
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
            Self::Noise(e) => write!(f, "{e}"),
            Self::Duplicate { index } => {
                write!(f, "rollout {index} was already fed in this iteration")
            }
            Self::FeedSetTooSmall { rollouts, capacity } => write!(
                f,
                "the feed set holds {capacity} indices, fewer than the {rollouts} rollouts"
            ),
            Self::TemperAfterFeed { fed } => write!(
                f,
                "the temperature is set before feeding; {fed} rollouts were already fed"
            ),
        }
    }
}

impl core::error::Error for FeedError {}

impl From<NoiseError> for FeedError {
    fn from(e: NoiseError) -> Self {
        Self::Noise(e)
    }
}

impl From<core::convert::Infallible> for FeedError {
    fn from(never: core::convert::Infallible) -> Self {
        match never {}
    }
}

/// Normals supplied by the caller ([`NoiseTensor`](crate::noise::NoiseTensor)) that do not fit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum NoiseError {
    /// The tensor's length is not a non-zero multiple of `N * NU`.
    Shape {
        /// The number of values given.
        len: usize,
        /// `N * NU`, the values of one rollout.
        per_rollout: usize,
    },
    /// A rollout index beyond the rollouts the tensor holds.
    MissingRollout {
        /// The rollout asked for.
        index: u32,
        /// The rollouts the tensor holds.
        rollouts: usize,
    },
}

impl fmt::Display for NoiseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Shape { len, per_rollout } => write!(
                f,
                "a noise tensor of {len} values is not a non-zero multiple of N * NU = {per_rollout}"
            ),
            Self::MissingRollout { index, rollouts } => write!(
                f,
                "the noise tensor holds {rollouts} rollouts, not rollout {index}"
            ),
        }
    }
}

impl core::error::Error for NoiseError {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn six_significant_digits_without_core_float_formatting() {
        let cases = [
            (0.0, "0"),
            (-1.0, "-1"),
            (2000.0, "2000"),
            (1e-4, "1e-4"),
            (-1.5e-4, "-1.5e-4"),
            (0.02, "2e-2"),
            (4.567891234, "4.56789"),
            (123456.7, "123457"),
            (999999.6, "1e6"),
            (1.0e300, "1e300"),
            (f64::NAN, "NaN"),
            (f64::NEG_INFINITY, "-inf"),
            (12.5, "12.5"),
            (10.0, "10"),
            (1.05, "1.05"),
        ];
        for (v, want) in cases {
            assert_eq!(format!("{}", Sig6(v)), want, "{v}");
        }
    }

    #[test]
    fn messages_name_the_field_value_and_range() {
        let e = ParamError::OutOfRange {
            field: "lambda",
            value: -1.0,
            allowed: "(0, inf), finite",
        };
        assert_eq!(
            format!("{e}"),
            "lambda = -1 is outside the allowed range (0, inf), finite"
        );
    }
}
