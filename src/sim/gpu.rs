//! GPU host side of the batched evaluator (wgpu): adapter selection, the
//! arithmetic probe, buffers reused across calls, batches split to fit the
//! device's limits, and errors turned into `Error::Device` for the caller's
//! fallback.

use super::batch::layout::{binding, bytes};
use super::batch::{ArithMode, BatchMachine, BatchOut, Candidates, Header, Out, Params};
use crate::error::{Error, Result};
use bytemuck::Zeroable;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use wgpu::util::DeviceExt;

const KERNEL: &str = include_str!("../../shaders/cycle.wgsl");
const PROBE: &str = include_str!("../../shaders/probe.wgsl");
/// `@workgroup_size` of the kernel's entry point.
const WORKGROUP: u32 = 64;
/// Entry points of the two shaders.
const KERNEL_ENTRY: &str = "cycle";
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

fn instance() -> wgpu::Instance {
    wgpu::Instance::new(wgpu::InstanceDescriptor { backends: wgpu::Backends::PRIMARY, ..wgpu::InstanceDescriptor::new_without_display_handle() })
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

/// All adapters of the primary backends (Vulkan, Metal, DX12), best first.
pub fn adapters() -> Vec<AdapterSummary> {
    let mut a = pollster::block_on(instance().enumerate_adapters(wgpu::Backends::PRIMARY));
    a.sort_by_key(|x| rank(&x.get_info()));
    a.iter().map(|x| AdapterSummary::from(&x.get_info())).collect()
}

/// One set of per-chunk buffers; the host fills one set while the GPU runs
/// the other's chunk.
struct Buffers {
    params: wgpu::Buffer,
    headers: wgpu::Buffer,
    pieces: wgpu::Buffer,
    outs: wgpu::Buffer,
    ivs: wgpu::Buffer,
    states: wgpu::Buffer,
    read_outs: wgpu::Buffer,
    read_ivs: wgpu::Buffer,
    /// Capacities in elements: candidates, pieces, interval pairs.
    cap: (u64, u64, u64),
}

/// A chunk submitted and not yet read back.
struct Inflight {
    slot: usize,
    index: wgpu::SubmissionIndex,
    out_bytes: u64,
    iv_bytes: u64,
}

/// A source of candidates for `Gpu::run_stream` (a chunk the caller built,
/// handed back with its results).
pub trait ChunkSource {
    /// The chunk's candidates (`first_piece` indexes its own `pieces`).
    fn candidates(&self) -> &Candidates;
}

impl ChunkSource for &Candidates {
    fn candidates(&self) -> &Candidates {
        self
    }
}

/// A source chunk being evaluated: its ranges, submitted in order, and the
/// results read back so far.
struct Job<S> {
    src: S,
    /// Interval slots per candidate in its results.
    mi: usize,
    ranges: Vec<(usize, usize)>,
    submitted: usize,
    collected: usize,
    out: Vec<Out>,
    intervals: Vec<[f32; 2]>,
}

/// Candidates per chunk when a batch is split to overlap host and GPU work
/// (`ECOCAM_GPU_CHUNK` sets it). Chunks run one after another, so one chunk
/// must fill the device by itself: 2^18 threads is about an H100's 132 SMs x
/// 2 048 resident threads. The batches of an optimisation (tens to a few
/// thousand candidates) stay one chunk each; on llvmpipe, chunks of 64
/// candidates (one workgroup, one thread) made 256 laws 1.9x slower.
pub const DEFAULT_CHUNK: usize = 1 << 18;

/// A GPU ready to evaluate batches.
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::ComputePipeline,
    /// The adapter.
    pub info: AdapterSummary,
    /// What this adapter's `fma` and denormals do (probed at start).
    pub arith: ArithMode,
    /// Two buffer sets, used by turns.
    bufs: [Option<Buffers>; 2],
    /// The machines' tables, end to end, as last uploaded.
    table: Option<(wgpu::Buffer, Vec<[f32; 4]>)>,
    /// Candidates per chunk when a batch is split to overlap host work with
    /// the GPU's (`DEFAULT_CHUNK`, or `ECOCAM_GPU_CHUNK`); at least 1.
    pub chunk: usize,
    max_binding: u64,
    lost: Arc<AtomicBool>,
    /// Shaders loaded as SPIR-V with every float operation `NoContraction`.
    pub exact: bool,
}

/// Storage bindings of the probe: (binding, read-only).
const PROBE_BINDINGS: [(u32, bool); 2] = [(0, true), (1, false)];

/// A compute pipeline with an explicit layout (passthrough modules carry no
/// reflection), from decorated SPIR-V when `exact`, else from WGSL.
fn make_pipeline(d: &wgpu::Device, wgsl: &str, name: &str, entry: &'static str, storage: &[(u32, bool)], exact: bool) -> Result<wgpu::ComputePipeline> {
    let mut entries: Vec<wgpu::BindGroupLayoutEntry> = storage
        .iter()
        .map(|&(binding, read_only)| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer { ty: wgpu::BufferBindingType::Storage { read_only }, has_dynamic_offset: false, min_binding_size: None },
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
    let layout = d.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor { label: Some(name), bind_group_layouts: &[Some(&bgl)], immediate_size: 0 });
    let module = if exact {
        let words = super::spirv::compile(wgsl, name)?;
        let desc = wgpu::ShaderModuleDescriptorPassthrough {
            label: Some(name),
            spirv: Some(std::borrow::Cow::Owned(words)),
            entry_points: std::borrow::Cow::Owned(vec![wgpu::PassthroughShaderEntryPoint { name: std::borrow::Cow::Borrowed(entry), workgroup_size: (0, 0, 0) }]),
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
    /// Open the best adapter (or the first whose name contains `ECOCAM_ADAPTER`).
    pub fn new() -> Result<Gpu> {
        let inst = instance();
        let mut all = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::PRIMARY));
        all.sort_by_key(|x| rank(&x.get_info()));
        if let Ok(want) = std::env::var("ECOCAM_ADAPTER") {
            all.retain(|a| a.get_info().name.to_lowercase().contains(&want.to_lowercase()));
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
        let exact = adapter.features().contains(wgpu::Features::PASSTHROUGH_SHADERS) && std::env::var("ECOCAM_NO_PASSTHROUGH").is_err();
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
        device.on_uncaptured_error(Arc::new(|e| eprintln!("ecocam: GPU error: {e}")));
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipeline = make_pipeline(&device, KERNEL, "cycle.wgsl", KERNEL_ENTRY, &binding::STORAGE, exact)?;
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(device_err("shader", e));
        }
        let max_binding = (limits.max_storage_buffer_binding_size as u64).min(limits.max_buffer_size);
        let mut g = Gpu { device, queue, pipeline, info: AdapterSummary::from(&info), arith: ArithMode::default(), bufs: [None, None], table: None, chunk: default_chunk(), max_binding, lost, exact };
        g.arith = g.probe()?;
        Ok(g)
    }

    /// Run `shaders/probe.wgsl`: is `fma` fused, are denormals flushed?
    fn probe(&self) -> Result<ArithMode> {
        let d = &self.device;
        let a = 1.0f32 + 2f32.powi(-12);
        // fma(a, a, -1) keeps 2^-24 only when fused; 2^-70 squared is denormal.
        let inp: [f32; 4] = [a, -1.0, 2f32.powi(-70), 0.0];
        let p = make_pipeline(d, PROBE, "probe.wgsl", PROBE_ENTRY, &PROBE_BINDINGS, self.exact)?;
        let ib = d.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents: bytemuck::cast_slice(&inp), usage: wgpu::BufferUsages::STORAGE });
        let ob = d.create_buffer(&wgpu::BufferDescriptor { label: None, size: 16, usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC, mapped_at_creation: false });
        let rb = d.create_buffer(&wgpu::BufferDescriptor { label: None, size: 16, usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST, mapped_at_creation: false });
        let bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &p.get_bind_group_layout(0),
            entries: &[wgpu::BindGroupEntry { binding: 0, resource: ib.as_entire_binding() }, wgpu::BindGroupEntry { binding: 1, resource: ob.as_entire_binding() }],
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

    fn ensure(&mut self, slot: usize, table: &[[f32; 4]], machines: usize, n: u64, pieces: u64, ivs: u64) {
        let d = &self.device;
        let fits = self.bufs[slot].as_ref().is_some_and(|b| b.cap.0 >= n && b.cap.1 >= pieces && b.cap.2 >= ivs && b.params.size() >= machines as u64 * bytes::PARAMS);
        if !fits {
            // Grow to at least double, so repeated calls with growing batches reallocate rarely.
            let old = self.bufs[slot].as_ref().map_or((0, 0, 0), |b| b.cap);
            let cap = (n.max(old.0).max(64), pieces.max(old.1).max(64), ivs.max(old.2).max(64));
            let storage = |label, size: u64, extra| {
                d.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size, usage: wgpu::BufferUsages::STORAGE | extra, mapped_at_creation: false })
            };
            let cd = wgpu::BufferUsages::COPY_DST;
            let cs = wgpu::BufferUsages::COPY_SRC;
            let read = |label, size| d.create_buffer(&wgpu::BufferDescriptor { label: Some(label), size, usage: wgpu::BufferUsages::MAP_READ | cd, mapped_at_creation: false });
            let out_sz = cap.0 * bytes::OUT;
            let iv_sz = cap.2 * bytes::INTERVAL;
            self.bufs[slot] = Some(Buffers {
                params: storage("machines", machines.max(4) as u64 * bytes::PARAMS, cd),
                headers: storage("headers", cap.0 * bytes::HEADER, cd),
                pieces: storage("pieces", cap.1 * bytes::PIECE, cd),
                outs: storage("outs", out_sz, cs),
                ivs: storage("ivs", iv_sz, cs),
                states: storage("states", cap.0 * bytes::LOOP, cd),
                read_outs: read("read_outs", out_sz),
                read_ivs: read("read_ivs", iv_sz),
                cap,
            });
        }
        // The queue orders this write after the submissions that read the old table.
        if self.table.as_ref().is_none_or(|t| t.1 != table) {
            let size = table.len() as u64 * bytes::TABLE_ENTRY;
            if self.table.as_ref().is_none_or(|t| t.0.size() < size) {
                self.table = Some((storage_buffer(d, "table", size), vec![]));
            }
            let t = self.table.as_mut().unwrap();
            self.queue.write_buffer(&t.0, 0, bytemuck::cast_slice(table));
            t.1 = table.to_vec();
        }
    }

    /// Largest chunk (in candidates, from `start`, at most `max_n`) whose
    /// buffers fit one binding.
    fn chunk_end(&self, c: &Candidates, start: usize, mi: u64, max_n: usize) -> usize {
        let mut end = start;
        let mut pieces = 0u64;
        let lim = self.max_binding;
        while end < c.len() && end - start < max_n {
            let np = c.headers[end].n_pieces as u64;
            let n = (end - start + 1) as u64;
            if (pieces + np) * bytes::PIECE > lim || n * bytes::LOOP > lim || n * mi * bytes::INTERVAL > lim || n > 4_000_000 {
                break;
            }
            pieces += np;
            end += 1;
        }
        end.max(start + 1)
    }

    /// Candidates per chunk for a batch of `n`: one chunk up to `chunk`, else
    /// equal chunks of at most `chunk`.
    pub fn chunk_len(&self, n: usize) -> usize {
        let chunk = self.chunk.max(1);
        if n <= chunk {
            n.max(1)
        } else {
            n.div_ceil(n.div_ceil(chunk))
        }
    }

    /// Evaluate a batch. Any device failure comes back as `Error::Device`;
    /// the caller decides to fall back.
    pub fn run(&mut self, m: &BatchMachine, c: &Candidates) -> Result<BatchOut> {
        self.run_on(&[m], c)
    }

    /// Evaluate a batch whose candidates name their machine in `ms`
    /// (`Header::machine`): one `Params` per machine, their tables end to end.
    /// A batch above `chunk` candidates runs as double-buffered chunks.
    pub fn run_on(&mut self, ms: &[&BatchMachine], c: &Candidates) -> Result<BatchOut> {
        let mut whole = Some(c);
        let mut res = None;
        self.run_stream(ms, || whole.take(), |_, o| res = Some(o))?;
        Ok(res.expect("one source chunk, handed back"))
    }

    /// Evaluate the chunks `next` yields, in order, handing each with its
    /// results to `done`. Two buffer sets take turns: chunk k+1 is built (by
    /// `next`) and uploaded while the GPU runs chunk k, and chunk k's results
    /// are read back and handed on while the GPU runs chunk k+1. A source
    /// chunk above `chunk` candidates or one binding is split further.
    /// A candidate's bits do not depend on its chunk (tested).
    pub fn run_stream<S: ChunkSource>(&mut self, ms: &[&BatchMachine], mut next: impl FnMut() -> Option<S>, mut done: impl FnMut(S, BatchOut)) -> Result<()> {
        self.check_lost()?;
        let mut params = Vec::with_capacity(ms.len());
        let mut table: Vec<[f32; 4]> = vec![];
        for m in ms {
            params.push(Params { tab_base: (table.len() / 3) as u32, ..m.params });
            table.extend_from_slice(&m.table);
        }
        let mut jobs: std::collections::VecDeque<Job<S>> = Default::default();
        // Sequence number of `jobs.front()`.
        let mut first = 0usize;
        let mut pending: Option<(usize, Inflight)> = None;
        let mut turn = 0usize;
        loop {
            let at = match jobs.iter().position(|j| j.submitted < j.ranges.len()) {
                Some(at) => at,
                None => match next() {
                    Some(src) => {
                        let c = src.candidates();
                        let (mi, max_n) = (c.max_intervals().max(1), self.chunk_len(c.len()));
                        let mut ranges = vec![];
                        let mut start = 0;
                        while start < c.len() {
                            let end = self.chunk_end(c, start, mi as u64, max_n);
                            ranges.push((start, end));
                            start = end;
                        }
                        jobs.push_back(Job { src, mi, ranges, submitted: 0, collected: 0, out: vec![], intervals: vec![] });
                        Self::hand_on(&mut jobs, &mut first, &mut done);
                        continue;
                    }
                    None => break,
                },
            };
            let j = &mut jobs[at];
            let (start, end) = j.ranges[j.submitted];
            j.submitted += 1;
            let f = self.submit(turn % 2, &params, &table, j.src.candidates(), start, end, j.mi)?;
            turn += 1;
            if let Some((seq, prev)) = pending.replace((first + at, f)) {
                self.collect_into(&mut jobs[seq - first], prev)?;
                Self::hand_on(&mut jobs, &mut first, &mut done);
            }
        }
        if let Some((seq, prev)) = pending {
            self.collect_into(&mut jobs[seq - first], prev)?;
            Self::hand_on(&mut jobs, &mut first, &mut done);
        }
        debug_assert!(jobs.is_empty());
        Ok(())
    }

    /// Hand on the finished jobs at the front, in order.
    fn hand_on<S: ChunkSource>(jobs: &mut std::collections::VecDeque<Job<S>>, first: &mut usize, done: &mut impl FnMut(S, BatchOut)) {
        while jobs.front().is_some_and(|j| j.collected == j.ranges.len()) {
            let j = jobs.pop_front().unwrap();
            *first += 1;
            done(j.src, BatchOut { out: j.out, intervals: j.intervals, max_intervals: j.mi });
        }
    }

    fn collect_into<S>(&self, j: &mut Job<S>, f: Inflight) -> Result<()> {
        let (o, iv) = self.collect(f)?;
        j.out.extend_from_slice(&o);
        j.intervals.extend_from_slice(&iv);
        j.collected += 1;
        Ok(())
    }

    fn check_lost(&self) -> Result<()> {
        if self.lost.load(Ordering::SeqCst) {
            return Err(Error::Device("the GPU device was lost".into()));
        }
        Ok(())
    }

    /// Upload candidates `start..end` of `c` into buffer set `slot` and
    /// submit their dispatches and readback copies; returns without waiting.
    #[allow(clippy::too_many_arguments)]
    fn submit(&mut self, slot: usize, machines: &[Params], table: &[[f32; 4]], c: &Candidates, start: usize, end: usize, mi: usize) -> Result<Inflight> {
        let n = end - start;
        let p0 = c.headers[start].first_piece as usize;
        let p1 = c.headers[end - 1].first_piece as usize + c.headers[end - 1].n_pieces as usize;
        let headers: Vec<Header> = c.headers[start..end].iter().map(|h| Header { first_piece: h.first_piece - p0 as u32, ..*h }).collect();
        // The dispatch's fields, the same in every machine's copy.
        let params: Vec<Params> = machines.iter().map(|p| Params { n_candidates: n as u32, max_intervals: mi as u32, ..*p }).collect();
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        self.ensure(slot, table, params.len(), n as u64, (p1 - p0) as u64, (n * mi) as u64);
        let b = self.bufs[slot].as_ref().unwrap();
        let tb = &self.table.as_ref().unwrap().0;
        let q = &self.queue;
        q.write_buffer(&b.params, 0, bytemuck::cast_slice(&params));
        q.write_buffer(&b.headers, 0, bytemuck::cast_slice(&headers));
        q.write_buffer(&b.pieces, 0, bytemuck::cast_slice(&c.pieces[p0..p1]));
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &self.pipeline.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry { binding: binding::PARAMS, resource: b.params.as_entire_binding() },
                wgpu::BindGroupEntry { binding: binding::TABLE, resource: tb.as_entire_binding() },
                wgpu::BindGroupEntry { binding: binding::HEADERS, resource: b.headers.as_entire_binding() },
                wgpu::BindGroupEntry { binding: binding::PIECES, resource: b.pieces.as_entire_binding() },
                wgpu::BindGroupEntry { binding: binding::OUTS, resource: b.outs.as_entire_binding() },
                wgpu::BindGroupEntry { binding: binding::IVS, resource: b.ivs.as_entire_binding() },
                wgpu::BindGroupEntry { binding: binding::STATES, resource: b.states.as_entire_binding() },
            ],
        });
        let groups = (n as u32).div_ceil(WORKGROUP);
        let gx = groups.min(65_535);
        let gy = groups.div_ceil(gx);
        let max_total = headers.iter().map(|h| h.n_ticks as u64 * (params[h.machine as usize].warmup as u64 + 1)).max().unwrap_or(0);
        let slice = params.iter().map(|p| p.slice).min().unwrap_or(16);
        let dispatches = max_total.div_ceil(slice as u64).max(1);
        let mut enc = self.device.create_command_encoder(&Default::default());
        enc.clear_buffer(&b.states, 0, Some(n as u64 * bytes::LOOP));
        {
            // Each dispatch advances every candidate by one slice of ticks;
            // WebGPU orders the dispatches' storage accesses.
            let mut cp = enc.begin_compute_pass(&Default::default());
            cp.set_pipeline(&self.pipeline);
            cp.set_bind_group(0, &bg, &[]);
            for _ in 0..dispatches {
                cp.dispatch_workgroups(gx, gy, 1);
            }
        }
        let out_bytes = n as u64 * bytes::OUT;
        let iv_bytes = (n * mi) as u64 * bytes::INTERVAL;
        enc.copy_buffer_to_buffer(&b.outs, 0, &b.read_outs, 0, out_bytes);
        enc.copy_buffer_to_buffer(&b.ivs, 0, &b.read_ivs, 0, iv_bytes);
        let index = q.submit([enc.finish()]);
        if let Some(e) = pollster::block_on(val.pop()) {
            drop(oom);
            return Err(device_err("validation", e));
        }
        if let Some(e) = pollster::block_on(oom.pop()) {
            return Err(device_err("out of memory", e));
        }
        Ok(Inflight { slot, index, out_bytes, iv_bytes })
    }

    /// Wait for a submitted chunk (only that one: a later submission keeps
    /// running) and read its results back.
    fn collect(&self, f: Inflight) -> Result<(Vec<Out>, Vec<[f32; 2]>)> {
        let b = self.bufs[f.slot].as_ref().unwrap();
        let (so, si) = (b.read_outs.slice(..f.out_bytes), b.read_ivs.slice(..f.iv_bytes));
        let (tx, rx) = std::sync::mpsc::channel();
        for s in [&so, &si] {
            let tx = tx.clone();
            s.map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
        }
        self.device.poll(wgpu::PollType::Wait { submission_index: Some(f.index), timeout: None }).map_err(|e| device_err("poll", e))?;
        for _ in 0..2 {
            rx.recv().map_err(|e| device_err("map", e))?.map_err(|e| device_err("map", e))?;
        }
        let o: Vec<Out> = bytemuck::cast_slice(&so.get_mapped_range().map_err(|e| device_err("map range", e))?).to_vec();
        let iv: Vec<[f32; 2]> = bytemuck::cast_slice(&si.get_mapped_range().map_err(|e| device_err("map range", e))?).to_vec();
        b.read_outs.unmap();
        b.read_ivs.unmap();
        self.check_lost()?;
        Ok((o, iv))
    }

    fn read_prefix<T: bytemuck::Pod + Zeroable>(&self, b: &wgpu::Buffer, bytes: u64) -> Result<Vec<T>> {
        let slice = b.slice(..bytes);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device.poll(wgpu::PollType::wait_indefinitely()).map_err(|e| device_err("poll", e))?;
        rx.recv().map_err(|e| device_err("map", e))?.map_err(|e| device_err("map", e))?;
        let v = bytemuck::cast_slice(&slice.get_mapped_range().map_err(|e| device_err("map range", e))?).to_vec();
        b.unmap();
        Ok(v)
    }
}

/// `ECOCAM_GPU_CHUNK` if set to a positive number, else `DEFAULT_CHUNK`
/// (said on stderr when the variable is set to something else).
fn default_chunk() -> usize {
    let Ok(v) = std::env::var("ECOCAM_GPU_CHUNK") else { return DEFAULT_CHUNK };
    match v.trim().parse::<usize>() {
        Ok(n) if n > 0 => n,
        _ => {
            eprintln!("ecocam: ECOCAM_GPU_CHUNK = {v:?} is not a positive whole number of candidates; using {DEFAULT_CHUNK}");
            DEFAULT_CHUNK
        }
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
