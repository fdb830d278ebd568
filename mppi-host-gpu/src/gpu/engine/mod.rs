//! The GPU rollout engine: pipelines, bind group and buffers built once, one submission and one
//! small readback per control step.
//!
//! Per [`improve`](mppi_core::RolloutEngine::improve) call the host writes the step block
//! (noise base of `(seed, iteration)`, `t0`, `x0`, the plan) and, only when the configuration
//! changed, the configuration block; four dispatches run the rollouts and the update; the new
//! plan and the status come back.

use mppi_core::{Config, Plan, RolloutEngine, UpdateStatus, Weighting, nalgebra::SVector};

mod config;
mod groups;
mod readback;
mod shader;

pub use groups::PerVehicleWeights;
pub use readback::RolloutData;

use super::context::map_read;
use super::{GpuContext, GpuError, GpuModel, VehicleBlock};

/// How rollouts map onto invocations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Launch {
    /// One invocation per rollout, the state in registers (Fig. 1).
    #[default]
    PerRollout,
    /// One invocation per vehicle of a rollout, the vehicles of a rollout in one workgroup
    /// (Sec. V.A); needs [`GpuModel::vehicles`].
    PerVehicle,
}

/// Build options of a [`GpuEngine`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GpuEngineOptions {
    /// Invocation layout.
    pub launch: Launch,
    /// Invocations per workgroup of the per-rollout kernel (default 64).
    pub workgroup_size: u32,
}

impl Default for GpuEngineOptions {
    fn default() -> Self {
        Self {
            launch: Launch::PerRollout,
            workgroup_size: 64,
        }
    }
}

/// What a run of the per-vehicle launch does with each vehicle's share of the cost (the
/// configuration word `CFG_GROUPS`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum GroupsMode {
    /// Nothing: the team's cost alone, the joint weights.
    Joint = 0,
    /// Writes the shares for the host to read back (the sampler per vehicle).
    Record = 1,
    /// Writes the shares and weighs each vehicle by its own (the update per vehicle).
    Update = 2,
}

/// Words of the configuration block before the matrices.
const CFG_HEAD: usize = 13;
/// Words of the step block before `x0`.
const STEP_HEAD: usize = 4;
/// Words of the status after the plan in the output.
const STATUS_WORDS: usize = 8;

/// Word offsets of the two storage blocks. The work block holds, in order: the slots (four
/// words per step and weight group), the weighted sums of the perturbations, the new plan and
/// the status (the two read back), then each group's temperature and mean cost.
struct Layout {
    cfg_len: usize,
    off_step: usize,
    in_len: usize,
    /// Groups weighed apart at most: the vehicles in the per-vehicle launch, else 1.
    groups: usize,
    w_mean: usize,
    w_out: usize,
    w_temp: usize,
    w_gmean: usize,
    w_len: usize,
}

impl Layout {
    fn new(nx: usize, nu: usize, n: usize, groups: usize) -> Self {
        let cfg_len = CFG_HEAD + 2 * nu * nu + 2 * nu;
        let off_step = cfg_len;
        let in_len = off_step + STEP_HEAD + nx + n * nu;
        let w_mean = 4 * n * groups;
        let w_out = w_mean + n * nu;
        let w_temp = w_out + n * nu + STATUS_WORDS;
        let w_gmean = w_temp + groups;
        let w_len = w_gmean + groups;
        Self {
            cfg_len,
            off_step,
            in_len,
            groups,
            w_mean,
            w_out,
            w_temp,
            w_gmean,
            w_len,
        }
    }
}

struct Buffers {
    capacity: u32,
    costs: wgpu::Buffer,
    dus: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
}

/// The wgpu rollout engine for a [`GpuModel`] with `NX` states, `NU` controls, horizon `N`.
pub struct GpuEngine<M, const NX: usize, const NU: usize, const N: usize> {
    ctx: GpuContext,
    model: M,
    options: GpuEngineOptions,
    layout: Layout,
    bgl: wgpu::BindGroupLayout,
    inb: wgpu::Buffer,
    work: wgpu::Buffer,
    params: wgpu::Buffer,
    grid: wgpu::Buffer,
    grid_len: usize,
    staging: wgpu::Buffer,
    bufs: Buffers,
    rollout: wgpu::ComputePipeline,
    fit: wgpu::ComputePipeline,
    slots: wgpu::ComputePipeline,
    mean: wgpu::ComputePipeline,
    apply: wgpu::ComputePipeline,
    rollout_groups_per: u32,
    cfg_words: Vec<u32>,
    step_words: Vec<u32>,
    last_k: u32,
}

impl<M, const NX: usize, const NU: usize, const N: usize> std::fmt::Debug
    for GpuEngine<M, NX, NU, N>
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuEngine")
            .field("adapter", &self.ctx.adapter_description())
            .field("launch", &self.options.launch)
            .field("capacity", &self.bufs.capacity)
            .finish()
    }
}

fn storage_entry(binding: u32, read_only: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty: wgpu::BufferBindingType::Storage { read_only },
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    }
}

fn buffer(ctx: &GpuContext, label: &str, bytes: u64, usage: wgpu::BufferUsages) -> wgpu::Buffer {
    ctx.device().create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(4),
        usage,
        mapped_at_creation: false,
    })
}

impl<M, const NX: usize, const NU: usize, const N: usize> GpuEngine<M, NX, NU, N>
where
    M: GpuModel<NX, NU>,
{
    /// Builds the engine for `model` on `ctx`, sized for `config` (which must be validated
    /// for horizon `N`). Everything is built here, once.
    pub fn new(
        ctx: &GpuContext,
        model: M,
        config: &Config<f32, NU>,
        options: GpuEngineOptions,
    ) -> Result<Self, GpuError> {
        if config.horizon() != N {
            return Err(GpuError::Config(format!(
                "config validated for horizon {} but the engine's N is {N}",
                config.horizon()
            )));
        }
        let lim = ctx.limits().clone();
        let groups = match (options.launch, model.vehicles()) {
            (Launch::PerVehicle, Some(b)) => b.vehicles.max(1),
            _ => 1,
        };
        let layout = Layout::new(NX, NU, N, groups);
        let reduce_wg = lim
            .max_compute_invocations_per_workgroup
            .min(lim.max_compute_workgroup_size_x)
            .min(256);
        // The tree reductions need a power of two.
        let reduce_wg = 1u32 << (31 - reduce_wg.max(1).leading_zeros());
        GpuContext::fits(
            "reduction workgroup memory (bytes)",
            u64::from(reduce_wg) * 12,
            u64::from(lim.max_compute_workgroup_storage_size),
        )?;
        let max_groups = u64::from(lim.max_compute_workgroups_per_dimension);
        GpuContext::fits("horizon N (update workgroups in x)", N as u64, max_groups)?;
        GpuContext::fits(
            "controls NU (update workgroups in y)",
            NU as u64,
            max_groups,
        )?;
        let (source, rollout_groups_per) = Self::source(&model, &layout, options, reduce_wg, &lim)?;
        let module = ctx.shader(model.name(), &source)?;
        let dev = ctx.device();
        let bgl = dev.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("mppi"),
            entries: &[
                storage_entry(0, true),
                storage_entry(1, false),
                storage_entry(2, false),
                storage_entry(3, false),
                storage_entry(4, true),
                storage_entry(5, true),
            ],
        });
        let pl = dev.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("mppi"),
            bind_group_layouts: &[Some(&bgl)],
            immediate_size: 0,
        });
        let rollout = ctx.pipeline(&pl, &module, "rollout")?;
        let fit = ctx.pipeline(&pl, &module, "fit_temperature")?;
        let slots = ctx.pipeline(&pl, &module, "reduce_slots")?;
        let mean = ctx.pipeline(&pl, &module, "reduce_mean")?;
        let apply = ctx.pipeline(&pl, &module, "apply")?;
        use wgpu::BufferUsages as U;
        let inb = buffer(
            ctx,
            "in",
            (layout.in_len * 4) as u64,
            U::STORAGE | U::COPY_DST,
        );
        let work = buffer(
            ctx,
            "work",
            (layout.w_len * 4) as u64,
            U::STORAGE | U::COPY_SRC,
        );
        let out_bytes = ((N * NU + STATUS_WORDS) * 4) as u64;
        let staging = buffer(ctx, "staging", out_bytes, U::MAP_READ | U::COPY_DST);
        let p = model.params();
        let pbytes: &[u8] = bytemuck::bytes_of(&p);
        let params = buffer(ctx, "params", pbytes.len() as u64, U::STORAGE | U::COPY_DST);
        ctx.queue().write_buffer(&params, 0, pbytes);
        let g = model.grid();
        let grid = buffer(ctx, "grid", (g.len() * 4) as u64, U::STORAGE | U::COPY_DST);
        GpuContext::fits(
            "grid (bytes)",
            (g.len() * 4) as u64,
            lim.max_storage_buffer_binding_size,
        )?;
        if !g.is_empty() {
            ctx.queue().write_buffer(&grid, 0, bytemuck::cast_slice(&g));
        }
        let rows = Self::cost_rows(&model, options.launch);
        let bufs = Self::alloc(
            ctx,
            &bgl,
            &inb,
            &work,
            &params,
            &grid,
            config.rollouts(),
            rows,
        )?;
        Ok(Self {
            ctx: ctx.clone(),
            grid_len: g.len(),
            model,
            options,
            layout,
            bgl,
            inb,
            work,
            params,
            grid,
            staging,
            bufs,
            rollout,
            fit,
            slots,
            mean,
            apply,
            rollout_groups_per,
            cfg_words: Vec::new(),
            step_words: Vec::new(),
            last_k: 0,
        })
    }

    fn check_block(b: &VehicleBlock) -> Result<(), GpuError> {
        if b.vehicles == 0 || b.vehicles * b.nxv != NX || b.vehicles * b.nuv != NU {
            return Err(GpuError::Config(format!(
                "vehicle layout {} x ({} states, {} controls) does not stack to NX = {NX}, NU = {NU}",
                b.vehicles, b.nxv, b.nuv
            )));
        }
        if !b.nuv.is_multiple_of(2) || b.nxv < 3 {
            return Err(GpuError::Config(format!(
                "per-vehicle mode needs an even number of controls per vehicle (got {}) and at \
                 least 3 states (a position) per vehicle (got {})",
                b.nuv, b.nxv
            )));
        }
        Ok(())
    }

    /// Rows of `N` costs per rollout in the cost buffer: the team's, then in the per-vehicle
    /// launch each vehicle's share (weights per vehicle).
    fn cost_rows(model: &M, launch: Launch) -> u64 {
        match (launch, model.vehicles()) {
            (Launch::PerVehicle, Some(b)) => 1 + b.vehicles as u64,
            _ => 1,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn alloc(
        ctx: &GpuContext,
        bgl: &wgpu::BindGroupLayout,
        inb: &wgpu::Buffer,
        work: &wgpu::Buffer,
        params: &wgpu::Buffer,
        grid: &wgpu::Buffer,
        k: u32,
        rows: u64,
    ) -> Result<Buffers, GpuError> {
        let lim = ctx.limits();
        let cost_bytes = u64::from(k) * N as u64 * 4;
        let du_bytes = cost_bytes * NU as u64;
        let max = lim.max_storage_buffer_binding_size.min(lim.max_buffer_size);
        GpuContext::fits("cost buffer K * N * 4 (bytes)", cost_bytes, max)?;
        let cost_bytes = cost_bytes * rows;
        GpuContext::fits(
            "cost buffer with each vehicle's share K * N * (1 + M) * 4 (bytes)",
            cost_bytes,
            max,
        )?;
        GpuContext::fits("perturbation buffer K * N * NU * 4 (bytes)", du_bytes, max)?;
        use wgpu::BufferUsages as U;
        let costs = buffer(ctx, "costs", cost_bytes, U::STORAGE | U::COPY_SRC);
        let dus = buffer(ctx, "dus", du_bytes, U::STORAGE | U::COPY_SRC);
        let bind_group = ctx.device().create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("mppi"),
            layout: bgl,
            entries: &[
                (0, inb),
                (1, &costs),
                (2, &dus),
                (3, work),
                (4, params),
                (5, grid),
            ]
            .map(|(binding, b)| wgpu::BindGroupEntry {
                binding,
                resource: b.as_entire_binding(),
            }),
        });
        Ok(Buffers {
            capacity: k,
            costs,
            dus,
            bind_group,
        })
    }

    /// The model.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// Replaces the model's parameters and grid (e.g. moved obstacles, a new goal): uploads
    /// them; the pipelines stay.
    pub fn set_model(&mut self, model: M) -> Result<(), GpuError> {
        let p = model.params();
        self.ctx
            .queue()
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&p));
        let g = model.grid();
        if g.len() != self.grid_len {
            return Err(GpuError::Config(format!(
                "the grid changed size ({} -> {} values); build a new engine",
                self.grid_len,
                g.len()
            )));
        }
        if !g.is_empty() {
            self.ctx
                .queue()
                .write_buffer(&self.grid, 0, bytemuck::cast_slice(&g));
        }
        self.model = model;
        Ok(())
    }

    /// The context (adapter) the engine runs on.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// The invocation layout.
    pub fn launch(&self) -> Launch {
        self.options.launch
    }

    /// Reads back the new plan and the status of the last [`run`](Self::run). The plan is
    /// copied unless the update is degenerate; with `partial` (weights per vehicle, where a
    /// degenerate vehicle keeps its channels and the others move) it is copied anyway.
    fn read_update(
        &self,
        config: &Config<f32, NU>,
        plan: &mut Plan<f32, NU, N>,
        partial: bool,
    ) -> Result<UpdateStatus<f32>, GpuError> {
        let out_bytes = ((N * NU + STATUS_WORDS) * 4) as u64;
        let bytes = map_read(&self.ctx, &self.staging, out_bytes)?;
        let out: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes);
        let (steps, status) = out.split_at(N * NU);
        let word = |i: usize| status.get(i).copied().unwrap_or(0.0);
        let tau = match config.ess_target() {
            Some(_) => word(6),
            None => config.weight_temperature(),
        };
        let degenerate = word(4).to_bits() != 0;
        let rollouts = word(2).to_bits();
        let non_finite = word(3).to_bits();
        if !degenerate || partial {
            for (u, chunk) in plan.iter_mut().zip(steps.chunks_exact(NU)) {
                for (dst, src) in u.iter_mut().zip(chunk) {
                    *dst = *src;
                }
            }
        }
        if degenerate {
            // Nothing of the device's status but the counts is meaningful.
            return Ok(UpdateStatus::degenerate(rollouts, non_finite));
        }
        Ok(UpdateStatus {
            min_cost: word(0),
            mean_cost: word(5),
            effective_samples: word(1),
            rollouts,
            non_finite,
            degenerate,
            temperature: tau,
        })
    }

    /// The reduction, mean and apply passes, and the copy of their output to the staging buffer.
    fn encode_update(
        &self,
        enc: &mut wgpu::CommandEncoder,
        config: &Config<f32, NU>,
        mode: GroupsMode,
    ) {
        let slots = if config.params().weighting == Weighting::Total {
            1
        } else {
            N as u32
        };
        let groups = match mode {
            GroupsMode::Update => self.layout.groups as u32,
            _ => 1,
        };
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("mppi update"),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &self.bufs.bind_group, &[]);
            if config.ess_target().is_some() {
                pass.set_pipeline(&self.fit);
                pass.dispatch_workgroups(groups, 1, 1);
            }
            pass.set_pipeline(&self.slots);
            pass.dispatch_workgroups(slots, groups, 1);
            pass.set_pipeline(&self.mean);
            pass.dispatch_workgroups(N as u32, NU as u32, 1);
            pass.set_pipeline(&self.apply);
            pass.dispatch_workgroups(1, 1, 1);
        }
        let out_bytes = ((N * NU + STATUS_WORDS) * 4) as u64;
        enc.copy_buffer_to_buffer(
            &self.work,
            (self.layout.w_out * 4) as u64,
            &self.staging,
            0,
            out_bytes,
        );
    }

    /// One iteration on the device: the rollouts, the fit of an adaptive temperature, the
    /// reductions, the mean and the apply, in one submission.
    fn run(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &Plan<f32, NU, N>,
        iteration: u64,
        mode: GroupsMode,
    ) -> Result<(), GpuError> {
        self.ctx.check_alive()?;
        self.check_config(config)?;
        let k = config.rollouts();
        let groups = k.div_ceil(self.rollout_groups_per);
        GpuContext::fits(
            "rollout workgroups (K / rollouts per workgroup)",
            u64::from(groups),
            u64::from(self.ctx.limits().max_compute_workgroups_per_dimension),
        )?;
        if k > self.bufs.capacity {
            self.bufs = Self::alloc(
                &self.ctx,
                &self.bgl,
                &self.inb,
                &self.work,
                &self.params,
                &self.grid,
                k,
                Self::cost_rows(&self.model, self.options.launch),
            )?;
        }
        let changed = self.pack_config(config, mode);
        let queue = self.ctx.queue();
        if changed {
            queue.write_buffer(&self.inb, 0, bytemuck::cast_slice(&self.cfg_words));
        }
        let base = mppi_core::noise::iteration_base(config.params().seed, iteration);
        let w = &mut self.step_words;
        w.clear();
        w.extend([base as u32, (base >> 32) as u32, t0.to_bits(), 0]);
        w.extend(x0.iter().map(|v| v.to_bits()));
        for u in plan.iter() {
            w.extend(u.iter().map(|v| v.to_bits()));
        }
        queue.write_buffer(
            &self.inb,
            (self.layout.off_step * 4) as u64,
            bytemuck::cast_slice(w),
        );
        let mut enc = self
            .ctx
            .device()
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("mppi"),
            });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("mppi rollouts"),
                timestamp_writes: None,
            });
            pass.set_bind_group(0, &self.bufs.bind_group, &[]);
            pass.set_pipeline(&self.rollout);
            pass.dispatch_workgroups(groups, 1, 1);
        }
        self.encode_update(&mut enc, config, mode);
        queue.submit([enc.finish()]);
        self.last_k = k;
        Ok(())
    }
}

impl<M, const NX: usize, const NU: usize, const N: usize> RolloutEngine<f32, NX, NU, N>
    for GpuEngine<M, NX, NU, N>
where
    M: GpuModel<NX, NU>,
{
    type Error = GpuError;

    fn improve(
        &mut self,
        config: &Config<f32, NU>,
        x0: &SVector<f32, NX>,
        t0: f32,
        plan: &mut Plan<f32, NU, N>,
        iteration: u64,
    ) -> Result<UpdateStatus<f32>, GpuError> {
        // An adaptive temperature is fitted on the device, between the rollouts and the
        // reductions (`fit_temperature`), and comes back in status word 6.
        self.run(config, x0, t0, plan, iteration, GroupsMode::Joint)?;
        self.read_update(config, plan, false)
    }
}
