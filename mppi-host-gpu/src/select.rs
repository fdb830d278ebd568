//! The `--engine gpu|cpu|auto` policy: which engine a run takes, and why.
//!
//! `auto` takes a hardware GPU when there is one and the native CPU engine otherwise; a
//! software adapter (Mesa lavapipe / llvmpipe, WARP, SwiftShader) is never chosen by `auto`,
//! only by an explicit `gpu`. The caller builds the engine for its model from the
//! [`Selection`] and prints [`Selection::describe`].

use std::fmt;
use std::str::FromStr;

use crate::gpu::{AdapterPolicy, GpuContext, GpuError};

/// What the user asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum DeviceChoice {
    /// The wgpu engine on any adapter (software ones included); fails without one.
    Gpu,
    /// The native threaded CPU engine.
    Cpu,
    /// A hardware GPU if present, else the CPU engine.
    #[default]
    Auto,
}

impl FromStr for DeviceChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "gpu" => Ok(Self::Gpu),
            "cpu" => Ok(Self::Cpu),
            "auto" => Ok(Self::Auto),
            other => Err(format!(
                "unknown engine `{other}`: expected gpu, cpu or auto"
            )),
        }
    }
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Gpu => "gpu",
            Self::Cpu => "cpu",
            Self::Auto => "auto",
        })
    }
}

/// The engine a run takes.
#[derive(Debug)]
pub enum Selection {
    /// The GPU engine on this context.
    Gpu(GpuContext),
    /// The CPU engine; `reason` says why (asked for, or why `auto` found no GPU).
    Cpu {
        /// Why the CPU engine was taken.
        reason: String,
    },
}

impl Selection {
    /// One line for the log: the engine and the adapter, or why the CPU.
    pub fn describe(&self) -> String {
        match self {
            Selection::Gpu(ctx) => {
                let soft = if ctx.is_software() {
                    " [software adapter: functional, not fast]"
                } else {
                    ""
                };
                format!("engine: gpu on {}{soft}", ctx.adapter_description())
            }
            Selection::Cpu { reason } => format!("engine: cpu ({reason})"),
        }
    }
}

/// Applies the policy. Only `gpu` can fail (no adapter at all, or a device error); `auto`
/// falls back to the CPU and says why.
pub fn select_engine(kind: DeviceChoice) -> Result<Selection, GpuError> {
    match kind {
        DeviceChoice::Cpu => Ok(Selection::Cpu {
            reason: "asked for with --engine cpu".into(),
        }),
        DeviceChoice::Gpu => GpuContext::new(AdapterPolicy::Any).map(Selection::Gpu),
        DeviceChoice::Auto => match GpuContext::new(AdapterPolicy::HardwareOnly) {
            Ok(ctx) => Ok(Selection::Gpu(ctx)),
            Err(e) => Ok(Selection::Cpu {
                reason: format!("auto: no hardware GPU ({e})"),
            }),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn engine_kinds_parse_and_print() {
        for k in [DeviceChoice::Gpu, DeviceChoice::Cpu, DeviceChoice::Auto] {
            assert_eq!(k.to_string().parse::<DeviceChoice>(), Ok(k));
        }
        assert_eq!("GPU".parse::<DeviceChoice>(), Ok(DeviceChoice::Gpu));
        assert!(
            "tpu"
                .parse::<DeviceChoice>()
                .unwrap_err()
                .contains("gpu, cpu or auto")
        );
    }

    #[test]
    fn cpu_is_taken_when_asked_and_auto_never_takes_a_software_adapter() {
        let s = select_engine(DeviceChoice::Cpu).unwrap();
        assert!(matches!(s, Selection::Cpu { .. }));
        if let Selection::Gpu(ctx) = select_engine(DeviceChoice::Auto).unwrap() {
            assert!(
                !ctx.is_software(),
                "auto took {}",
                ctx.adapter_description()
            );
        }
    }
}
