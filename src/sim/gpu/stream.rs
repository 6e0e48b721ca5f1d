//! Batches through the GPU: buffers reused across calls, a batch split into
//! chunks that fit the device's limits, and two buffer sets used by turns so
//! that the host builds and decodes chunks while the GPU runs another.

use super::{device_err, storage_buffer, Gpu, WORKGROUP};
use crate::error::{Error, Result};
use crate::sim::batch::layout::{binding, bytes};
use crate::sim::batch::{BatchMachine, BatchOut, Candidates, Header, Out, Params};
use bytemuck::Zeroable;
use std::sync::atomic::Ordering;

/// One set of per-chunk buffers; the host fills one set while the GPU runs
/// the other's chunk.
pub(super) struct Buffers {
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

impl Gpu {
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
