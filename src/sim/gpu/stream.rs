//! Batches through the GPU: buffers reused across calls, a batch split into
//! chunks that fit the device's limits, and two buffer sets used by turns so
//! that the host builds and decodes chunks while the GPU runs another.

use super::{device_err, storage_buffer, Gpu, WORKGROUP};
use crate::error::{Error, Result};
use crate::sim::batch::layout::{binding, bytes, BusHeader, BusOut, NO_TRACE};
use crate::sim::batch::{BatchMachine, BatchOut, Candidates, Header, Out, Params};
use bytemuck::Zeroable;
use std::sync::atomic::Ordering;

/// A chunk read back: outputs, interval records, inverter-energy traces and
/// bus outputs.
type Readback = (Vec<Out>, Vec<[f32; 2]>, Vec<f32>, Vec<BusOut>);

/// Capacities of a buffer set, in elements.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Caps {
    /// Candidates.
    n: u64,
    /// Law pieces.
    pieces: u64,
    /// Interval pairs.
    ivs: u64,
    /// Inverter-energy trace slots.
    eins: u64,
    /// Machine candidates of several axes on one bus.
    buses: u64,
    /// Their axes.
    bus_axes: u64,
}

impl Caps {
    fn holds(&self, o: &Caps) -> bool {
        self.n >= o.n
            && self.pieces >= o.pieces
            && self.ivs >= o.ivs
            && self.eins >= o.eins
            && self.buses >= o.buses
            && self.bus_axes >= o.bus_axes
    }
    /// Each at least `o`'s, and at least 64 (WebGPU buffers are never empty).
    fn grown(&self, o: &Caps) -> Caps {
        let g = |a: u64, b: u64| a.max(b).max(64);
        Caps {
            n: g(self.n, o.n),
            pieces: g(self.pieces, o.pieces),
            ivs: g(self.ivs, o.ivs),
            eins: g(self.eins, o.eins),
            buses: g(self.buses, o.buses),
            bus_axes: g(self.bus_axes, o.bus_axes),
        }
    }
}

/// One set of per-chunk buffers; the host fills one set while the GPU runs
/// the other's chunk.
pub(super) struct Buffers {
    params: wgpu::Buffer,
    headers: wgpu::Buffer,
    pieces: wgpu::Buffer,
    outs: wgpu::Buffer,
    ivs: wgpu::Buffer,
    states: wgpu::Buffer,
    eins: wgpu::Buffer,
    bus_headers: wgpu::Buffer,
    bus_axes: wgpu::Buffer,
    bus_outs: wgpu::Buffer,
    bus_states: wgpu::Buffer,
    read_outs: wgpu::Buffer,
    read_ivs: wgpu::Buffer,
    read_eins: wgpu::Buffer,
    read_bus_outs: wgpu::Buffer,
    cap: Caps,
}

/// A chunk submitted and not yet read back: its byte counts, and where its
/// traces and buses go in the whole batch's.
struct Inflight {
    slot: usize,
    index: wgpu::SubmissionIndex,
    out_bytes: u64,
    iv_bytes: u64,
    /// Trace slots read back (0 unless kept), first slot in the batch.
    eins: (u64, usize),
    /// Buses read back, first bus in the batch.
    buses: (u64, usize),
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
    eins: Vec<f32>,
    buses: Vec<BusOut>,
}

impl Gpu {
    fn ensure(&mut self, slot: usize, table: &[[f32; 4]], machines: usize, need: Caps) {
        let d = &self.device;
        let fits = self.bufs[slot].as_ref().is_some_and(|b| b.cap.holds(&need) && b.params.size() >= machines as u64 * bytes::PARAMS);
        if !fits {
            // Grow to at least double, so repeated calls with growing batches reallocate rarely.
            let cap = self.bufs[slot].as_ref().map_or(Caps::default(), |b| b.cap).grown(&need);
            let storage = |label, size: u64, extra| {
                d.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size,
                    usage: wgpu::BufferUsages::STORAGE | extra,
                    mapped_at_creation: false,
                })
            };
            let cd = wgpu::BufferUsages::COPY_DST;
            let cs = wgpu::BufferUsages::COPY_SRC;
            let read = |label, size| {
                d.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(label),
                    size,
                    usage: wgpu::BufferUsages::MAP_READ | cd,
                    mapped_at_creation: false,
                })
            };
            let out_sz = cap.n * bytes::OUT;
            let iv_sz = cap.ivs * bytes::INTERVAL;
            let ein_sz = cap.eins * bytes::EIN;
            let bus_sz = cap.buses * bytes::BUS_OUT;
            self.bufs[slot] = Some(Buffers {
                params: storage("machines", machines.max(4) as u64 * bytes::PARAMS, cd),
                headers: storage("headers", cap.n * bytes::HEADER, cd),
                pieces: storage("pieces", cap.pieces * bytes::PIECE, cd),
                outs: storage("outs", out_sz, cs),
                ivs: storage("ivs", iv_sz, cs),
                states: storage("states", cap.n * bytes::LOOP, cd),
                eins: storage("eins", ein_sz, cs),
                bus_headers: storage("bus_headers", cap.buses * bytes::BUS_HEADER, cd),
                bus_axes: storage("bus_axes", cap.bus_axes * 4, cd),
                bus_outs: storage("bus_outs", bus_sz, cs),
                bus_states: storage("bus_states", cap.buses * bytes::BUS_LOOP, cd),
                read_outs: read("read_outs", out_sz),
                read_ivs: read("read_ivs", iv_sz),
                read_eins: read("read_eins", ein_sz),
                read_bus_outs: read("read_bus_outs", bus_sz),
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
    /// buffers fit one binding, ending between machine candidates (`groups`:
    /// the first candidate of each candidate's machine candidate, or itself).
    fn chunk_end(&self, c: &Candidates, groups: &[usize], warmup: &[u32], start: usize, mi: u64, max_n: usize) -> usize {
        let mut end = start;
        let (mut pieces, mut eins) = (0u64, 0u64);
        let lim = self.max_binding;
        while end < c.len() && end - start < max_n {
            let h = &c.headers[end];
            let np = h.n_pieces as u64;
            let ne = if h.trace != NO_TRACE { h.n_ticks as u64 * (warmup[h.machine as usize] as u64 + 1) } else { 0 };
            let n = (end - start + 1) as u64;
            if (pieces + np) * bytes::PIECE > lim
                || n * bytes::LOOP > lim
                || n * mi * bytes::INTERVAL > lim
                || (eins + ne) * bytes::EIN > lim
                || n > 4_000_000
            {
                break;
            }
            pieces += np;
            eins += ne;
            end += 1;
        }
        // Never split a machine candidate's axes: end before it (or, when it
        // alone is the chunk, after it).
        if end < c.len() && groups[end] < end {
            if groups[end] > start {
                end = groups[end];
            } else {
                while end < c.len() && groups[end] == groups[start] {
                    end += 1;
                }
            }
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
    pub fn run_stream<S: ChunkSource>(
        &mut self,
        ms: &[&BatchMachine],
        mut next: impl FnMut() -> Option<S>,
        mut done: impl FnMut(S, BatchOut),
    ) -> Result<()> {
        self.check_lost()?;
        let mut params = Vec::with_capacity(ms.len());
        let warmup: Vec<u32> = ms.iter().map(|m| m.params.warmup).collect();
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
                        let groups = groups_of(c);
                        let mut ranges = vec![];
                        let mut start = 0;
                        while start < c.len() {
                            let end = self.chunk_end(c, &groups, &warmup, start, mi as u64, max_n);
                            ranges.push((start, end));
                            start = end;
                        }
                        let eins = vec![0f32; if c.keep_traces { c.trace_len } else { 0 }];
                        let buses = vec![BusOut::zeroed(); c.buses.len()];
                        jobs.push_back(Job { src, mi, ranges, submitted: 0, collected: 0, out: vec![], intervals: vec![], eins, buses });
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
            done(j.src, BatchOut { out: j.out, intervals: j.intervals, max_intervals: j.mi, eins: j.eins, buses: j.buses });
        }
    }

    fn collect_into<S>(&self, j: &mut Job<S>, f: Inflight) -> Result<()> {
        let ((e_at, b_at), (ne, nb)) = ((f.eins.1, f.buses.1), (f.eins.0 as usize, f.buses.0 as usize));
        let (o, iv, e, b) = self.collect(f)?;
        j.out.extend_from_slice(&o);
        j.intervals.extend_from_slice(&iv);
        j.eins[e_at..e_at + ne].copy_from_slice(&e);
        j.buses[b_at..b_at + nb].copy_from_slice(&b);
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
    /// submit their dispatches (the axes' `cycle`, then the buses of the
    /// machine candidates among them) and readback copies; returns without waiting.
    #[allow(clippy::too_many_arguments)]
    fn submit(
        &mut self,
        slot: usize,
        machines: &[Params],
        table: &[[f32; 4]],
        c: &Candidates,
        start: usize,
        end: usize,
        mi: usize,
    ) -> Result<Inflight> {
        let n = end - start;
        let p0 = c.headers[start].first_piece as usize;
        let p1 = c.headers[end - 1].first_piece as usize + c.headers[end - 1].n_pieces as usize;
        // This chunk's traces, from the first traced candidate's slot on.
        let t0 = c.headers[start..end].iter().filter(|h| h.trace != NO_TRACE).map(|h| h.trace).min().unwrap_or(0);
        let trace_slots = c.headers[start..end]
            .iter()
            .filter(|h| h.trace != NO_TRACE)
            .map(|h| (h.trace - t0) as u64 + h.n_ticks as u64 * (machines[h.machine as usize].warmup as u64 + 1))
            .max()
            .unwrap_or(0);
        let headers: Vec<Header> = c.headers[start..end]
            .iter()
            .map(|h| Header {
                first_piece: h.first_piece - p0 as u32,
                trace: if h.trace == NO_TRACE { NO_TRACE } else { h.trace - t0 },
                ..*h
            })
            .collect();
        // The machine candidates wholly in this chunk (chunks never split one).
        let buses: Vec<(usize, &BusHeader)> = c
            .buses
            .iter()
            .enumerate()
            .filter(|(_, b)| (c.bus_axes[b.first as usize] as usize) >= start && (c.bus_axes[b.first as usize] as usize) < end)
            .collect();
        let b0 = buses.first().map_or(0, |b| b.0);
        let mut bus_axes: Vec<u32> = vec![];
        let bus_slice = |b: &BusHeader| (24_576 / (b.n_axes + 2)).max(16);
        let bus_headers: Vec<BusHeader> = buses
            .iter()
            .map(|(_, b)| {
                let first = bus_axes.len() as u32;
                bus_axes.extend(c.bus_axes[b.first as usize..(b.first + b.n_axes) as usize].iter().map(|&a| a - start as u32));
                BusHeader { first, count: buses.len() as u32, slice: bus_slice(b), ..**b }
            })
            .collect();
        // The dispatch's fields, the same in every machine's copy.
        let params: Vec<Params> = machines.iter().map(|p| Params { n_candidates: n as u32, max_intervals: mi as u32, ..*p }).collect();
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let need = Caps {
            n: n as u64,
            pieces: (p1 - p0) as u64,
            ivs: (n * mi) as u64,
            eins: trace_slots,
            buses: bus_headers.len() as u64,
            bus_axes: bus_axes.len() as u64,
        };
        self.ensure(slot, table, params.len(), need);
        let b = self.bufs[slot].as_ref().unwrap();
        let tb = &self.table.as_ref().unwrap().0;
        let q = &self.queue;
        q.write_buffer(&b.params, 0, bytemuck::cast_slice(&params));
        q.write_buffer(&b.headers, 0, bytemuck::cast_slice(&headers));
        q.write_buffer(&b.pieces, 0, bytemuck::cast_slice(&c.pieces[p0..p1]));
        if !bus_headers.is_empty() {
            q.write_buffer(&b.bus_headers, 0, bytemuck::cast_slice(&bus_headers));
            q.write_buffer(&b.bus_axes, 0, bytemuck::cast_slice(&bus_axes));
        }
        let bg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &self.pipeline.get_bind_group_layout(0),
            entries: &[
                entry(binding::PARAMS, &b.params),
                entry(binding::TABLE, tb),
                entry(binding::HEADERS, &b.headers),
                entry(binding::PIECES, &b.pieces),
                entry(binding::OUTS, &b.outs),
                entry(binding::IVS, &b.ivs),
                entry(binding::STATES, &b.states),
                entry(binding::EINS, &b.eins),
            ],
        });
        let groups = |n: u32| {
            let g = n.div_ceil(WORKGROUP);
            let gx = g.min(65_535);
            (gx, g.div_ceil(gx))
        };
        let (gx, gy) = groups(n as u32);
        let max_total = headers.iter().map(|h| h.n_ticks as u64 * (params[h.machine as usize].warmup as u64 + 1)).max().unwrap_or(0);
        let slice = params.iter().map(|p| p.slice).min().unwrap_or(16);
        let dispatches = max_total.div_ceil(slice as u64).max(1);
        let mut enc = self.device.create_command_encoder(&Default::default());
        enc.clear_buffer(&b.states, 0, Some(n as u64 * bytes::LOOP));
        if !bus_headers.is_empty() {
            enc.clear_buffer(&b.bus_states, 0, Some(bus_headers.len() as u64 * bytes::BUS_LOOP));
        }
        {
            // Each dispatch advances every candidate by one slice of ticks;
            // WebGPU orders the dispatches' storage accesses.
            let mut cp = enc.begin_compute_pass(&Default::default());
            cp.set_pipeline(&self.pipeline);
            cp.set_bind_group(0, &bg, &[]);
            for _ in 0..dispatches {
                cp.dispatch_workgroups(gx, gy, 1);
            }
            if !bus_headers.is_empty() {
                let bbg = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: None,
                    layout: &self.bus_pipeline.get_bind_group_layout(0),
                    entries: &[
                        entry(binding::PARAMS, &b.params),
                        entry(binding::HEADERS, &b.headers),
                        entry(binding::EINS, &b.eins),
                        entry(binding::BUS_HEADERS, &b.bus_headers),
                        entry(binding::BUS_AXES, &b.bus_axes),
                        entry(binding::BUS_OUTS, &b.bus_outs),
                        entry(binding::BUS_STATES, &b.bus_states),
                    ],
                });
                let (bx, by) = groups(bus_headers.len() as u32);
                let bus_total =
                    bus_headers.iter().map(|h| (h.n_ticks as u64 * (h.warmup as u64 + 1)).div_ceil(h.slice as u64)).max().unwrap_or(1);
                cp.set_pipeline(&self.bus_pipeline);
                cp.set_bind_group(0, &bbg, &[]);
                for _ in 0..bus_total {
                    cp.dispatch_workgroups(bx, by, 1);
                }
            }
        }
        let out_bytes = n as u64 * bytes::OUT;
        let iv_bytes = (n * mi) as u64 * bytes::INTERVAL;
        let kept = if c.keep_traces { trace_slots } else { 0 };
        enc.copy_buffer_to_buffer(&b.outs, 0, &b.read_outs, 0, out_bytes);
        enc.copy_buffer_to_buffer(&b.ivs, 0, &b.read_ivs, 0, iv_bytes);
        if kept > 0 {
            enc.copy_buffer_to_buffer(&b.eins, 0, &b.read_eins, 0, kept * bytes::EIN);
        }
        if !bus_headers.is_empty() {
            enc.copy_buffer_to_buffer(&b.bus_outs, 0, &b.read_bus_outs, 0, bus_headers.len() as u64 * bytes::BUS_OUT);
        }
        let index = q.submit([enc.finish()]);
        if let Some(e) = pollster::block_on(val.pop()) {
            drop(oom);
            return Err(device_err("validation", e));
        }
        if let Some(e) = pollster::block_on(oom.pop()) {
            return Err(device_err("out of memory", e));
        }
        Ok(Inflight { slot, index, out_bytes, iv_bytes, eins: (kept, t0 as usize), buses: (bus_headers.len() as u64, b0) })
    }

    /// Wait for a submitted chunk (only that one: a later submission keeps
    /// running) and read its results back.
    fn collect(&self, f: Inflight) -> Result<Readback> {
        let b = self.bufs[f.slot].as_ref().unwrap();
        let mut slices = vec![(b.read_outs.slice(..f.out_bytes), &b.read_outs), (b.read_ivs.slice(..f.iv_bytes), &b.read_ivs)];
        if f.eins.0 > 0 {
            slices.push((b.read_eins.slice(..f.eins.0 * bytes::EIN), &b.read_eins));
        }
        if f.buses.0 > 0 {
            slices.push((b.read_bus_outs.slice(..f.buses.0 * bytes::BUS_OUT), &b.read_bus_outs));
        }
        let (tx, rx) = std::sync::mpsc::channel();
        for (s, _) in &slices {
            let tx = tx.clone();
            s.map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
        }
        self.device.poll(wgpu::PollType::Wait { submission_index: Some(f.index), timeout: None }).map_err(|e| device_err("poll", e))?;
        for _ in 0..slices.len() {
            rx.recv().map_err(|e| device_err("map", e))?.map_err(|e| device_err("map", e))?;
        }
        let bytes_of =
            |i: usize| -> Result<Vec<u8>> { Ok(slices[i].0.get_mapped_range().map_err(|e| device_err("map range", e))?.to_vec()) };
        let o: Vec<Out> = bytemuck::pod_collect_to_vec(&bytes_of(0)?);
        let iv: Vec<[f32; 2]> = bytemuck::pod_collect_to_vec(&bytes_of(1)?);
        let mut k = 2;
        let e: Vec<f32> = if f.eins.0 > 0 {
            k += 1;
            bytemuck::pod_collect_to_vec(&bytes_of(k - 1)?)
        } else {
            vec![]
        };
        let bo: Vec<BusOut> = if f.buses.0 > 0 { bytemuck::pod_collect_to_vec(&bytes_of(k)?) } else { vec![] };
        for (_, buf) in &slices {
            buf.unmap();
        }
        self.check_lost()?;
        Ok((o, iv, e, bo))
    }

    pub(super) fn read_prefix<T: bytemuck::Pod + Zeroable>(&self, b: &wgpu::Buffer, bytes: u64) -> Result<Vec<T>> {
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

/// For each candidate, the first candidate of the machine candidate (several
/// axes on one bus) it belongs to, or itself.
fn groups_of(c: &Candidates) -> Vec<usize> {
    let mut g: Vec<usize> = (0..c.len()).collect();
    for b in &c.buses {
        let axes = &c.bus_axes[b.first as usize..(b.first + b.n_axes) as usize];
        for &a in axes {
            g[a as usize] = axes[0] as usize;
        }
    }
    g
}

fn entry(binding: u32, buf: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry { binding, resource: buf.as_entire_binding() }
}
