//! GPU host side of the batched evaluator (wgpu): adapter selection, the
//! arithmetic probe, buffers reused across calls, batches split to fit the
//! device's limits, and errors turned into `Error::Device` for the caller's
//! fallback.

mod stream;

pub use stream::ChunkSource;

use super::batch::layout::binding;
use super::batch::ArithMode;
use crate::error::{Error, Result};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use stream::Buffers;
use wgpu::util::DeviceExt;

/// The kernel: `arith.wgsl`, `cycle.wgsl` and `bus.wgsl` in one module (two entry points).
const KERNEL: &str = concat!(
    include_str!("../../../shaders/arith.wgsl"),
    include_str!("../../../shaders/cycle.wgsl"),
    include_str!("../../../shaders/bus.wgsl")
);
const PROBE: &str = include_str!("../../../shaders/probe.wgsl");
/// `@workgroup_size` of the kernel's entry point.
const WORKGROUP: u32 = 64;
/// Entry points of the two shaders.
const KERNEL_ENTRY: &str = "cycle";
const BUS_ENTRY: &str = "bus_cycle";
const PROBE_ENTRY: &str = "main";

/// What `ecocam doctor` lists of an adapter.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AdapterSummary {
    /// Adapter name.
    pub name: String,
    /// Graphics API (Vulkan, Metal, DX12).
    pub backend: String,
    /// Discrete, integrated, virtual or CPU (software).
    pub device_type: String,
    /// Driver and its version.
    pub driver: String,
}

impl From<&wgpu::AdapterInfo> for AdapterSummary {
    fn from(i: &wgpu::AdapterInfo) -> Self {
        AdapterSummary {
            name: i.name.clone(),
            backend: format!("{:?}", i.backend),
            device_type: format!("{:?}", i.device_type),
            driver: format!("{} {}", i.driver, i.driver_info).trim().to_string(),
        }
    }
}

/// Run `f` with the process's standard error caught: GPU drivers print their
/// own lines when an instance starts (Mesa prints "XDG_RUNTIME_DIR is invalid
/// or not set in the environment" twice on a headless machine), and ecocam's
/// standard error keeps to its own words. Returns `f`'s value and the lines
/// caught, that harmless one dropped; the caller passes the rest on as notices.
fn caught_stderr<T>(f: impl FnOnce() -> T) -> (T, Vec<String>) {
    #[cfg(unix)]
    {
        use std::io::{Read, Seek};
        use std::os::unix::io::AsRawFd;
        static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
        let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
        let path = std::env::temp_dir().join(format!(".ecocam-stderr-{}-{:?}", std::process::id(), std::thread::current().id()));
        let Ok(mut file) = std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(true).open(&path) else {
            return (f(), vec![]);
        };
        let _ = std::fs::remove_file(&path);
        // SAFETY: plain descriptor calls; fd 2 is restored before returning.
        let saved = unsafe { libc::dup(2) };
        if saved < 0 || unsafe { libc::dup2(file.as_raw_fd(), 2) } < 0 {
            if saved >= 0 {
                unsafe { libc::close(saved) };
            }
            return (f(), vec![]);
        }
        let out = f();
        unsafe {
            libc::dup2(saved, 2);
            libc::close(saved);
        }
        let mut text = String::new();
        let _ = file.rewind().and_then(|_| file.read_to_string(&mut text));
        let lines = text.lines().map(str::trim).filter(|l| !l.is_empty() && !l.contains("XDG_RUNTIME_DIR")).map(str::to_string).collect();
        (out, lines)
    }
    #[cfg(not(unix))]
    {
        (f(), vec![])
    }
}

fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor {
        backends: wgpu::Backends::PRIMARY,
        ..wgpu::InstanceDescriptor::new_without_display_handle()
    })
}

/// Hardware first; llvmpipe and other software adapters last.
fn rank(i: &wgpu::AdapterInfo) -> u32 {
    match i.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// All adapters of the primary backends (Vulkan, Metal, DX12), best first,
/// and what the drivers said while they were listed.
pub fn adapters() -> (Vec<AdapterSummary>, Vec<String>) {
    caught_stderr(|| {
        let mut a = pollster::block_on(instance().enumerate_adapters(wgpu::Backends::PRIMARY));
        a.sort_by_key(|x| rank(&x.get_info()));
        a.iter().map(|x| AdapterSummary::from(&x.get_info())).collect()
    })
}

/// Candidates per chunk when a batch is split to overlap host and GPU work
/// (`ECOCAM_GPU_CHUNK` sets it). Chunks run one after another, so one chunk
/// must fill the device by itself: 2^18 threads is about an H100's 132 SMs x
/// 2 048 resident threads. The batches of an optimisation (tens to a few
/// thousand candidates) stay one chunk each; on llvmpipe, chunks of 64
/// candidates (one workgroup, one thread) made 256 laws 1.9x slower.
pub const DEFAULT_CHUNK: usize = 1 << 18;

/// How a GPU is opened (part of `sim::Execution`).
#[derive(Clone, Debug, PartialEq)]
pub struct GpuSettings {
    /// Open the first adapter whose name contains this, ignoring case
    /// (`ECOCAM_ADAPTER`). Default `None`: the best-ranked adapter.
    pub adapter: Option<String>,
    /// Load the kernel as SPIR-V with every float operation `NoContraction`
    /// where the adapter allows it. Default true (`ECOCAM_NO_PASSTHROUGH`
    /// clears it, to compare with the driver's own WGSL compilation).
    pub passthrough: bool,
    /// Candidates per chunk of a batch (`ECOCAM_GPU_CHUNK`). Default `DEFAULT_CHUNK`.
    pub chunk: usize,
}

impl Default for GpuSettings {
    fn default() -> Self {
        GpuSettings { adapter: None, passthrough: true, chunk: DEFAULT_CHUNK }
    }
}

/// A GPU ready to evaluate batches.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::ComputePipeline,
    /// The shared bus of several axes (`bus_cycle`).
    bus_pipeline: wgpu::ComputePipeline,
    /// The adapter.
    pub info: AdapterSummary,
    /// What this adapter's `fma` and denormals do (probed at start).
    pub arith: ArithMode,
    /// Two buffer sets, used by turns.
    bufs: [Option<Buffers>; 2],
    /// The machines' tables, end to end, as last uploaded.
    table: Option<(wgpu::Buffer, Vec<[f32; 4]>)>,
    /// Candidates per chunk when a batch is split to overlap host work with
    /// the GPU's (`GpuSettings::chunk`); at least 1.
    pub chunk: usize,
    max_binding: u64,
    lost: Arc<AtomicBool>,
    /// Errors the device reported outside a call (wgpu's uncaptured errors).
    errors: Arc<Mutex<Vec<String>>>,
    /// Shaders loaded as SPIR-V with every float operation `NoContraction`.
    pub exact: bool,
    /// What the driver printed on standard error while it opened (its
    /// harmless headless-machine line dropped), for the caller to pass on.
    pub driver_notes: Vec<String>,
}

/// Storage bindings of the probe: (binding, read-only).
const PROBE_BINDINGS: [(u32, bool); 2] = [(0, true), (1, false)];

/// A compute pipeline with an explicit layout (passthrough modules carry no
/// reflection), from decorated SPIR-V when `exact`, else from WGSL.
fn make_pipeline(
    d: &wgpu::Device,
    wgsl: &str,
    name: &str,
    entry: &'static str,
    storage: &[(u32, bool)],
    exact: bool,
) -> Result<wgpu::ComputePipeline> {
    let mut entries: Vec<wgpu::BindGroupLayoutEntry> = storage
        .iter()
        .map(|&(binding, read_only)| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        })
        .collect();
    if !storage.iter().any(|s| s.0 == binding::PARAMS) {
        entries.insert(
            0,
            wgpu::BindGroupLayoutEntry {
                binding: binding::PARAMS,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer { ty: wgpu::BufferBindingType::Uniform, has_dynamic_offset: false, min_binding_size: None },
                count: None,
            },
        );
    }
    let bgl = d.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some(name), entries: &entries });
    let layout = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(name),
        bind_group_layouts: &[Some(&bgl)],
        immediate_size: 0,
    });
    let module = if exact {
        let bindings: Vec<u32> = entries.iter().map(|e| e.binding).collect();
        let words = super::spirv::compile(wgsl, name, entry, &bindings)?;
        let desc = wgpu::ShaderModuleDescriptorPassthrough {
            label: Some(name),
            spirv: Some(std::borrow::Cow::Owned(words)),
            entry_points: std::borrow::Cow::Owned(vec![wgpu::PassthroughShaderEntryPoint {
                name: std::borrow::Cow::Borrowed(entry),
                workgroup_size: (WORKGROUP, 1, 1),
            }]),
            ..Default::default()
        };
        // SAFETY: the SPIR-V comes from naga's validated module with bounds
        // checks; only NoContraction decorations were added.
        unsafe { d.create_shader_module_passthrough(desc) }
    } else {
        d.create_shader_module(wgpu::ShaderModuleDescriptor { label: Some(name), source: wgpu::ShaderSource::Wgsl(wgsl.into()) })
    };
    Ok(d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(name),
        layout: Some(&layout),
        module: &module,
        entry_point: Some(entry),
        compilation_options: Default::default(),
        cache: None,
    }))
}

fn device_err(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Device(format!("{what}: {e}"))
}

impl Gpu {
    /// Open the best adapter with the default settings.
    pub fn new() -> Result<Gpu> {
        Self::open(&GpuSettings::default())
    }

    /// Open the best adapter, or the first whose name contains `s.adapter`;
    /// what its driver said on standard error meanwhile is in `driver_notes`.
    pub fn open(s: &GpuSettings) -> Result<Gpu> {
        let (g, notes) = caught_stderr(|| Self::open_caught(s));
        g.map(|mut g| {
            g.driver_notes = notes;
            g
        })
    }

    fn open_caught(s: &GpuSettings) -> Result<Gpu> {
        let inst = instance();
        let mut all = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::PRIMARY));
        all.sort_by_key(|x| rank(&x.get_info()));
        if let Some(want) = &s.adapter {
            let names: Vec<String> = all.iter().map(|a| a.get_info().name).collect();
            all.retain(|a| a.get_info().name.to_lowercase().contains(&want.to_lowercase()));
            if all.is_empty() && !names.is_empty() {
                return Err(Error::Device(format!(
                    "ECOCAM_ADAPTER={want:?} matches none of this machine's GPU adapters ({}); name a part of one, or unset it",
                    names.join(", ")
                )));
            }
        }
        let adapter = all.into_iter().next().ok_or_else(|| Error::Device("no GPU adapter found (Vulkan, Metal or DX12)".into()))?;
        let info = adapter.get_info();
        let al = adapter.limits();
        let limits = wgpu::Limits {
            max_storage_buffer_binding_size: al.max_storage_buffer_binding_size,
            max_buffer_size: al.max_buffer_size,
            max_compute_workgroups_per_dimension: al.max_compute_workgroups_per_dimension,
            ..wgpu::Limits::default()
        };
        let exact = adapter.features().contains(wgpu::Features::PASSTHROUGH_SHADERS) && s.passthrough;
        let required_features = if exact { wgpu::Features::PASSTHROUGH_SHADERS } else { wgpu::Features::empty() };
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("ecocam"),
            required_limits: limits.clone(),
            required_features,
            ..Default::default()
        }))
        .map_err(|e| device_err("request_device", e))?;
        let lost = Arc::new(AtomicBool::new(false));
        let l2 = lost.clone();
        device.set_device_lost_callback(move |_, _| l2.store(true, Ordering::SeqCst));
        let errors = Arc::new(Mutex::new(vec![]));
        let e2 = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e| e2.lock().expect("gpu errors").push(e.to_string())));
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipeline = make_pipeline(&device, KERNEL, "cycle.wgsl", KERNEL_ENTRY, &binding::STORAGE, exact)?;
        let bus_pipeline = make_pipeline(&device, KERNEL, "bus.wgsl", BUS_ENTRY, &binding::BUS_STORAGE, exact)?;
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(device_err("shader", e));
        }
        let max_binding = (limits.max_storage_buffer_binding_size as u64).min(limits.max_buffer_size);
        let mut g = Gpu {
            device,
            queue,
            pipeline,
            bus_pipeline,
            info: AdapterSummary::from(&info),
            arith: ArithMode::default(),
            bufs: [None, None],
            table: None,
            chunk: s.chunk.max(1),
            max_binding,
            lost,
            errors,
            exact,
            driver_notes: vec![],
        };
        g.arith = g.probe()?;
        Ok(g)
    }

    /// The errors the device reported outside a call since the last take.
    pub fn take_errors(&self) -> Vec<String> {
        std::mem::take(&mut *self.errors.lock().expect("gpu errors"))
    }

    /// Run `shaders/probe.wgsl`: is `fma` fused, are denormals flushed?
    fn probe(&self) -> Result<ArithMode> {
        let d = &self.device;
        let a = 1.0f32 + 2f32.powi(-12);
        // fma(a, a, -1) keeps 2^-24 only when fused; 2^-70 squared is denormal.
        let inp: [f32; 4] = [a, -1.0, 2f32.powi(-70), 0.0];
        let p = make_pipeline(d, PROBE, "probe.wgsl", PROBE_ENTRY, &PROBE_BINDINGS, self.exact)?;
        let ib = d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: None,
            contents: bytemuck::cast_slice(&inp),
            usage: wgpu::BufferUsages::STORAGE,
        });
        let ob = d.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: 16,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let rb = d.create_buffer(&wgpu::BufferDescriptor {
            label: None,
            size: 16,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &p.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: ib.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: ob.as_entire_binding() },
            ],
        });
        let mut enc = d.create_command_encoder(&Default::default());
        {
            let mut cp = enc.begin_compute_pass(&Default::default());
            cp.set_pipeline(&p);
            cp.set_bind_group(0, &bg, &[]);
            cp.dispatch_workgroups(1, 1, 1);
        }
        enc.copy_buffer_to_buffer(&ob, 0, &rb, 0, 16);
        self.queue.submit([enc.finish()]);
        let out: Vec<f32> = self.read_prefix(&rb, 16)?;
        let fused = out[0].to_bits() == a.mul_add(a, -1.0).to_bits();
        let unfused = out[0].to_bits() == (a * a - 1.0).to_bits();
        if !fused && !unfused {
            return Err(Error::Device(format!("fma probe gave {:e}: neither fused nor unfused IEEE arithmetic", out[0])));
        }
        Ok(ArithMode { fused_fma: fused, flush_denormals: out[1] == 0.0 })
    }
}

fn storage_buffer(d: &wgpu::Device, label: &str, size: u64) -> wgpu::Buffer {
    d.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}
