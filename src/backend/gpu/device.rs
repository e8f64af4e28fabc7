//! Adapter and device setup: which wgpu adapters exist, which one grove uses, and the device
//! requested with that adapter's own limits (so a search may bind 20+ storage buffers per stage and
//! use large workgroups, e.g. 32 buffers and 1024 invocations on Mesa's llvmpipe).

use super::choices::{AdapterChoice, ForestLayout, MlpKernel};
use crate::error::{Error, Result};
use std::fmt;

/// How to get a software adapter on a machine without a GPU.
pub const INSTALL_HINT: &str = "install a Vulkan driver: on Debian/Ubuntu `apt-get install -y mesa-vulkan-drivers libvulkan1` gives Mesa's llvmpipe (lavapipe) software adapter";

/// One adapter as `grove info` lists it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AdapterSummary {
    /// The adapter's name as the driver reports it (e.g. `llvmpipe (LLVM 15.0.6, 256 bits)`).
    pub name: String,
    /// The graphics API wgpu reaches it through (`Vulkan`, `Metal`, `Dx12`, `Gl`).
    pub backend: String,
    /// `DiscreteGpu`, `IntegratedGpu`, `VirtualGpu`, `Cpu` (software) or `Other`.
    pub device_type: String,
    /// The driver's name and version.
    pub driver: String,
    /// The largest storage buffer one binding may see, bytes.
    pub max_storage_buffer_binding_size: u64,
    /// The largest buffer, bytes.
    pub max_buffer_size: u64,
    /// Storage buffers one shader stage may bind (grove's search needs `STORAGE_BUFFERS`).
    pub max_storage_buffers_per_shader_stage: u32,
    /// Threads per workgroup.
    pub max_compute_invocations_per_workgroup: u32,
    /// Workgroups per dispatch dimension.
    pub max_compute_workgroups_per_dimension: u32,
    /// A software implementation (device type `Cpu`).
    pub software: bool,
}

impl fmt::Display for AdapterSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({}, {}{}): max storage buffer binding {} MiB, {} storage buffers per stage, {} invocations per workgroup",
            self.name,
            self.backend,
            self.device_type,
            if self.software { ", software" } else { "" },
            self.max_storage_buffer_binding_size >> 20,
            self.max_storage_buffers_per_shader_stage,
            self.max_compute_invocations_per_workgroup
        )
    }
}

fn summarize(adapter: &wgpu::Adapter) -> AdapterSummary {
    let info = adapter.get_info();
    let limits = adapter.limits();
    AdapterSummary {
        name: info.name.clone(),
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: format!("{} {}", info.driver, info.driver_info)
            .trim()
            .to_string(),
        max_storage_buffer_binding_size: limits.max_storage_buffer_binding_size,
        max_buffer_size: limits.max_buffer_size,
        max_storage_buffers_per_shader_stage: limits.max_storage_buffers_per_shader_stage,
        max_compute_invocations_per_workgroup: limits.max_compute_invocations_per_workgroup,
        max_compute_workgroups_per_dimension: limits.max_compute_workgroups_per_dimension,
        software: info.device_type == wgpu::DeviceType::Cpu,
    }
}

fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    // Compute only: Vulkan, Metal and DX12 (GL has no storage-buffer limits worth using).
    desc.backends = wgpu::Backends::PRIMARY;
    wgpu::Instance::new(desc)
}

fn rank(a: &wgpu::Adapter) -> u32 {
    match a.get_info().device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

fn enumerate(instance: &wgpu::Instance) -> Vec<wgpu::Adapter> {
    let mut all = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::PRIMARY));
    all.sort_by_key(rank);
    all
}

/// Every adapter wgpu finds (hardware first), with the limits that matter to grove, and the index
/// of the one `choice` would use (None when it finds none).
pub fn list_adapters(choice: AdapterChoice) -> (Vec<AdapterSummary>, Option<usize>) {
    let all = enumerate(&instance());
    let pick = pick(&all, choice);
    (all.iter().map(summarize).collect(), pick)
}

fn pick(all: &[wgpu::Adapter], choice: AdapterChoice) -> Option<usize> {
    let software = |a: &wgpu::Adapter| a.get_info().device_type == wgpu::DeviceType::Cpu;
    match choice {
        AdapterChoice::Auto => (!all.is_empty()).then_some(0),
        AdapterChoice::Hardware => all.iter().position(|a| !software(a)),
        AdapterChoice::Software => all.iter().position(software),
    }
}

/// A wgpu device and queue, requested with the adapter's own limits.
pub struct GpuContext {
    /// The logical device.
    pub device: wgpu::Device,
    /// Its queue (one for everything grove submits).
    pub queue: wgpu::Queue,
    /// Which adapter it is.
    pub adapter: AdapterSummary,
    /// The limits the device was requested with (the adapter's own).
    pub limits: wgpu::Limits,
    /// How searches on this device lay out their forests (blocked on hardware, rows on a
    /// software adapter, or what `GROVE_GPU_LAYOUT` says; see [`ForestLayout::for_adapter`]).
    pub forest_layout: ForestLayout,
    /// Whether the device has immediates (push constants), which [`MlpKernel::Lanes`] needs.
    pub immediates: bool,
    /// Which kernels evaluate an MLP on this device (`GROVE_GPU_MLP`, or
    /// [`MlpKernel::for_adapter`]'s choice).
    pub mlp_kernel: MlpKernel,
    /// The readback buffer of [`GpuContext::submit_and_read`] (`super::buffers`), kept between
    /// calls (made again only when a readback needs more room).
    pub(super) staging: std::sync::Mutex<Option<wgpu::Buffer>>,
}

impl fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("GpuContext")
            .field("adapter", &self.adapter)
            .finish_non_exhaustive()
    }
}

impl GpuContext {
    /// Opens the adapter `choice` selects. Errors say what was found and how to get an adapter.
    pub fn new(choice: AdapterChoice) -> Result<Self> {
        let instance = instance();
        let all = enumerate(&instance);
        let Some(i) = pick(&all, choice) else {
            let found: Vec<String> = all.iter().map(|a| summarize(a).to_string()).collect();
            let what = match choice {
                AdapterChoice::Auto => "no wgpu adapter (GPU or software) was found".to_string(),
                AdapterChoice::Hardware => "no hardware GPU adapter was found".to_string(),
                AdapterChoice::Software => "no software adapter was found".to_string(),
            };
            let found = if found.is_empty() {
                String::new()
            } else {
                format!(" (adapters present: {})", found.join("; "))
            };
            return Err(Error::config(format!(
                "{what}{found}; {INSTALL_HINT}, or use the CPU backend (`--backend cpu`)"
            )));
        };
        let adapter = &all[i];
        let limits = adapter.limits();
        // Immediates (push constants) where the adapter has them: `mlp_lanes.wgsl` needs them.
        let features = adapter.features() & wgpu::Features::IMMEDIATES;
        let immediates = !features.is_empty() && limits.max_immediate_size >= 4;
        let desc = wgpu::DeviceDescriptor {
            label: Some("grove"),
            required_features: features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::default(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let summary = summarize(adapter);
        let (device, queue) = pollster::block_on(adapter.request_device(&desc)).map_err(|e| {
            Error::config(format!(
                "cannot open a device on adapter {summary}: {e}; {INSTALL_HINT}"
            ))
        })?;
        let software = adapter.get_info().device_type == wgpu::DeviceType::Cpu;
        let forest_layout = ForestLayout::for_adapter(software)?;
        let mlp_kernel =
            MlpKernel::from_env()?.unwrap_or(MlpKernel::for_adapter(software, immediates));
        Ok(GpuContext {
            device,
            queue,
            adapter: summary,
            staging: std::sync::Mutex::new(None),
            limits,
            immediates,
            forest_layout,
            mlp_kernel,
        })
    }

    /// The same device and queue, its searches laying out their forests as `layout` and
    /// evaluating an MLP with `mlp` (to compare the choices, or test them all, in one process).
    pub fn with_choices(&self, layout: ForestLayout, mlp: MlpKernel) -> GpuContext {
        GpuContext {
            device: self.device.clone(),
            queue: self.queue.clone(),
            adapter: self.adapter.clone(),
            limits: self.limits.clone(),
            immediates: self.immediates,
            staging: std::sync::Mutex::new(None),
            forest_layout: layout,
            mlp_kernel: mlp,
        }
    }

    /// Compiles WGSL `source` as the shader `name`; a compile error names the shader and quotes
    /// the compiler's message.
    pub fn shader(&self, name: &str, source: &str) -> Result<wgpu::ShaderModule> {
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(Error::config(format!(
                "GPU shader `{name}` failed to compile: {e}"
            )));
        }
        Ok(module)
    }
}
