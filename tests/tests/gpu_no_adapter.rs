//! Without a usable adapter the context is an error that lists what was tried and how to fix
//! it, and `auto` falls back to the CPU engine saying why. (Its own test binary: it changes
//! the process environment.)

use mppi_host_gpu::gpu::{AdapterPolicy, GpuContext, GpuError};
use mppi_host_gpu::select::{DeviceChoice, Selection, select_engine};

#[test]
#[allow(unsafe_code)]
fn no_matching_adapter_is_an_error_that_says_what_was_tried() {
    // SAFETY: the only test of this binary; nothing else reads the environment concurrently.
    unsafe { std::env::set_var("WGPU_ADAPTER_NAME", "no-such-adapter-xyz") };
    let err = GpuContext::new(AdapterPolicy::Any).unwrap_err();
    let GpuError::NoAdapter { tried, hint } = &err else {
        panic!("expected NoAdapter, got {err}");
    };
    assert!(tried.iter().any(|t| t.starts_with("backends")), "{err}");
    assert!(hint.contains("mesa-vulkan-drivers"), "{err}");
    let text = err.to_string();
    assert!(text.contains("tried"), "{text}");
    match select_engine(DeviceChoice::Auto).unwrap() {
        Selection::Cpu { reason } => assert!(reason.contains("no hardware GPU"), "{reason}"),
        Selection::Gpu(ctx) => panic!("auto took {}", ctx.adapter_description()),
    }
    assert!(select_engine(DeviceChoice::Gpu).is_err());
    eprintln!("{text}");
}
