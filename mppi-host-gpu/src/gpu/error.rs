//! Errors of the GPU engine. Every failure is a value, never a panic.

use std::fmt;

/// Why the GPU engine could not be set up or could not run an iteration.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum GpuError {
    /// No adapter was usable.
    NoAdapter {
        /// What was tried (backends, adapters found and why each was refused).
        tried: Vec<String>,
        /// How to fix it.
        hint: String,
    },
    /// The adapter refused to create a device.
    RequestDevice(String),
    /// A configuration does not fit the adapter's limits.
    TooLarge {
        /// What does not fit (a buffer, a dispatch size, a workgroup).
        what: String,
        /// What the configuration needs.
        needed: u64,
        /// What the adapter allows.
        limit: u64,
    },
    /// A configuration does not match the engine (horizon, sizes, block layout).
    Config(String),
    /// The WGSL (a model's or the engine's) failed validation, or a pipeline could not be built.
    Shader(String),
    /// The device was lost (driver reset, GPU removed, out of memory).
    DeviceLost(String),
    /// The device reported an error outside any error scope (an invalid operation).
    Device(String),
    /// Mapping a result buffer for reading failed.
    Map(String),
    /// Waiting for the device failed (timeout or a poll error).
    Poll(String),
}

impl fmt::Display for GpuError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GpuError::NoAdapter { tried, hint } => {
                write!(f, "no usable GPU adapter; tried: ")?;
                if tried.is_empty() {
                    write!(f, "(nothing)")?;
                }
                for (i, t) in tried.iter().enumerate() {
                    write!(f, "{}{t}", if i == 0 { "" } else { "; " })?;
                }
                write!(f, ". {hint}")
            }
            GpuError::RequestDevice(e) => write!(f, "the adapter refused a device: {e}"),
            GpuError::TooLarge {
                what,
                needed,
                limit,
            } => write!(
                f,
                "{what} needs {needed} but the adapter allows at most {limit}; \
                 reduce the rollouts, the horizon or the model size"
            ),
            GpuError::Config(e) => write!(f, "configuration does not fit the GPU engine: {e}"),
            GpuError::Shader(e) => write!(f, "shader or pipeline failed validation: {e}"),
            GpuError::DeviceLost(e) => write!(f, "GPU device lost: {e}"),
            GpuError::Device(e) => write!(f, "GPU device error: {e}"),
            GpuError::Map(e) => write!(f, "mapping a GPU result buffer failed: {e}"),
            GpuError::Poll(e) => write!(f, "waiting for the GPU failed: {e}"),
        }
    }
}

impl std::error::Error for GpuError {}
