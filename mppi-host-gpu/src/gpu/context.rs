//! Device setup: which adapter, with which limits, and the device-lost flag.
//!
//! The environment is honoured as wgpu's own tools do: `WGPU_BACKEND` (e.g. `vulkan`) limits the
//! backends, `WGPU_ADAPTER_NAME` picks an adapter by a case-insensitive substring of its name.
//! Without a name the most capable adapter wins (discrete, integrated, virtual, other, CPU).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use super::GpuError;

/// Which adapters a context may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum AdapterPolicy {
    /// Any adapter, software ones (Mesa lavapipe / llvmpipe, WARP) included.
    #[default]
    Any,
    /// Only hardware GPUs: software adapters are refused (the `auto` engine choice).
    HardwareOnly,
}

/// A wgpu device and queue on one adapter, shared by every engine built on it.
#[derive(Clone, Debug)]
pub struct GpuContext {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: Arc<wgpu::AdapterInfo>,
    limits: Arc<wgpu::Limits>,
    lost: Arc<AtomicBool>,
    lost_reason: Arc<std::sync::Mutex<String>>,
    /// The first error no error scope caught (wgpu's default handler would panic).
    uncaptured: Arc<std::sync::Mutex<Option<String>>>,
}

fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// Whether an adapter is a software rasteriser running on the CPU.
pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    let name = info.name.to_lowercase();
    info.device_type == wgpu::DeviceType::Cpu
        || name.contains("llvmpipe")
        || name.contains("lavapipe")
        || name.contains("swiftshader")
        || name.contains("warp")
}

fn describe(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

impl GpuContext {
    /// A context on the best adapter allowed by `policy` and the environment.
    pub fn new(policy: AdapterPolicy) -> Result<Self, GpuError> {
        pollster::block_on(Self::new_async(policy))
    }

    async fn new_async(policy: AdapterPolicy) -> Result<Self, GpuError> {
        let desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        let backends = desc.backends;
        let instance = wgpu::Instance::new(desc);
        let adapters = instance.enumerate_adapters(backends).await;
        let wanted = std::env::var("WGPU_ADAPTER_NAME")
            .ok()
            .map(|s| s.to_lowercase());
        let mut tried = vec![format!("backends {backends:?}")];
        let mut best: Option<(u8, wgpu::Adapter)> = None;
        for a in adapters {
            let info = a.get_info();
            let d = describe(&info);
            if let Some(w) = &wanted
                && !info.name.to_lowercase().contains(w.as_str())
            {
                tried.push(format!("{d}: name does not match WGPU_ADAPTER_NAME={w}"));
                continue;
            }
            if policy == AdapterPolicy::HardwareOnly && is_software(&info) {
                tried.push(format!(
                    "{d}: a software adapter, refused by the hardware-only policy"
                ));
                continue;
            }
            let downlevel = a.get_downlevel_capabilities();
            if !downlevel
                .flags
                .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
            {
                tried.push(format!("{d}: no compute shaders"));
                continue;
            }
            tried.push(format!("{d}: usable"));
            let r = rank(info.device_type);
            if best.as_ref().is_none_or(|(br, _)| r < *br) {
                best = Some((r, a));
            }
        }
        let Some((_, adapter)) = best else {
            return Err(GpuError::NoAdapter {
                tried,
                hint: "install a Vulkan driver (e.g. `apt-get install mesa-vulkan-drivers \
                       libvulkan1` for the lavapipe CPU adapter, or the GPU vendor's driver), \
                       check WGPU_BACKEND / WGPU_ADAPTER_NAME, or use the CPU engine"
                    .into(),
            });
        };
        let info = adapter.get_info();
        // Ask for everything the adapter offers: the engine checks its own sizes against these.
        let limits = adapter.limits();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("mppi"),
                required_features: wgpu::Features::empty(),
                required_limits: limits.clone(),
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })
            .await
            .map_err(|e| GpuError::RequestDevice(e.to_string()))?;
        let lost = Arc::new(AtomicBool::new(false));
        let lost_reason = Arc::new(std::sync::Mutex::new(String::new()));
        {
            let lost = lost.clone();
            let why = lost_reason.clone();
            device.set_device_lost_callback(move |reason, msg| {
                if let Ok(mut w) = why.lock() {
                    *w = format!("{reason:?}: {msg}");
                }
                lost.store(true, Ordering::SeqCst);
            });
        }
        let uncaptured = Arc::new(std::sync::Mutex::new(None::<String>));
        {
            let slot = uncaptured.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                if let Ok(mut s) = slot.lock()
                    && s.is_none()
                {
                    *s = Some(e.to_string());
                }
            }));
        }
        Ok(Self {
            uncaptured,
            device,
            queue,
            info: Arc::new(info),
            limits: Arc::new(limits),
            lost,
            lost_reason,
        })
    }

    /// The device.
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }
    /// The queue.
    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }
    /// The adapter's description (name, backend, type).
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }
    /// `"name (backend, type)"`, for logs and benchmark output.
    pub fn adapter_description(&self) -> String {
        describe(&self.info)
    }
    /// Whether the adapter is a software one (lavapipe): functional, not fast.
    pub fn is_software(&self) -> bool {
        is_software(&self.info)
    }
    /// The device's limits (the adapter's best).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    /// `Err(DeviceLost)` once the device has been lost; `Err(Device)` with the first error that
    /// no error scope caught.
    pub fn check_alive(&self) -> Result<(), GpuError> {
        if self.lost.load(Ordering::SeqCst) {
            let why = self
                .lost_reason
                .lock()
                .map(|w| w.clone())
                .unwrap_or_else(|_| "unknown reason".into());
            return Err(GpuError::DeviceLost(why));
        }
        if let Some(e) = self.uncaptured.lock().ok().and_then(|mut s| s.take()) {
            return Err(GpuError::Device(e));
        }
        Ok(())
    }

    /// Destroys the device (as a driver reset would): every later call on an engine of this
    /// context returns [`GpuError::DeviceLost`]. For tests of the failure path.
    pub fn destroy_device(&self) {
        self.device.destroy();
    }

    /// Builds a shader module, turning a validation failure into [`GpuError::Shader`].
    pub fn shader(&self, label: &str, source: &str) -> Result<wgpu::ShaderModule, GpuError> {
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
        match pollster::block_on(scope.pop()) {
            Some(e) => Err(GpuError::Shader(format!("{label}: {e}"))),
            None => Ok(module),
        }
    }

    /// Builds a compute pipeline for `entry` of `module`, failures as [`GpuError::Shader`].
    pub fn pipeline(
        &self,
        layout: &wgpu::PipelineLayout,
        module: &wgpu::ShaderModule,
        entry: &str,
    ) -> Result<wgpu::ComputePipeline, GpuError> {
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        // The shader translators (naga) have internal assertions; a user's WGSL that trips one
        // is reported as a shader error rather than unwinding through the caller.
        let built = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            self.device
                .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(entry),
                    layout: Some(layout),
                    module,
                    entry_point: Some(entry),
                    compilation_options: wgpu::PipelineCompilationOptions::default(),
                    cache: None,
                })
        }));
        let popped = pollster::block_on(scope.pop());
        let p = built.map_err(|e| {
            let msg = e
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            GpuError::Shader(format!("pipeline {entry}: shader translator failed: {msg}"))
        })?;
        match popped {
            Some(e) => Err(GpuError::Shader(format!("pipeline {entry}: {e}"))),
            None => Ok(p),
        }
    }

    /// Checks a size against a limit.
    pub fn fits(what: &str, needed: u64, limit: u64) -> Result<(), GpuError> {
        if needed > limit {
            return Err(GpuError::TooLarge {
                what: what.into(),
                needed,
                limit,
            });
        }
        Ok(())
    }

    /// Submits nothing and waits for the queue; maps `wgpu`'s poll errors and device loss.
    pub fn wait(&self) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| GpuError::Poll(e.to_string()))?;
        self.check_alive()
    }

    /// Copies `size` bytes of `src` from `offset` back to the host (through a fresh staging
    /// buffer; the engine's hot path keeps its own). Used by tests and diagnostics.
    pub fn read_buffer(
        &self,
        src: &wgpu::Buffer,
        offset: u64,
        size: u64,
    ) -> Result<Vec<u8>, GpuError> {
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        enc.copy_buffer_to_buffer(src, offset, &staging, 0, size);
        self.queue.submit([enc.finish()]);
        map_read(self, &staging, size)
    }
}

/// Maps `staging` for reading, waits, and copies its first `size` bytes out.
pub(crate) fn map_read(
    ctx: &GpuContext,
    staging: &wgpu::Buffer,
    size: u64,
) -> Result<Vec<u8>, GpuError> {
    let (tx, rx) = std::sync::mpsc::channel();
    staging.map_async(wgpu::MapMode::Read, 0..size, move |r| {
        // The receiver lives until after the poll below; a failed send only means it is gone.
        let _ = tx.send(r);
    });
    ctx.wait()?;
    match rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(GpuError::Map(e.to_string())),
        Err(_) => return Err(GpuError::Map("the map callback never ran".into())),
    }
    let out = {
        let view = staging
            .get_mapped_range(0..size)
            .map_err(|e| GpuError::Map(e.to_string()))?;
        view.to_vec()
    };
    staging.unmap();
    Ok(out)
}
