use wgpu::util::DeviceExt;
fn main() {
    let inst = wgpu::Instance::new(wgpu::InstanceDescriptor { backends: wgpu::Backends::all(), ..wgpu::InstanceDescriptor::new_without_display_handle() });
    let adapters = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::all()));
    for a in &adapters { println!("adapter {:?}", a.get_info()); }
    let adapter = adapters.into_iter().next().expect("adapter");
    let (dev, q) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor::default())).unwrap();
    let src = r#"
@group(0) @binding(0) var<storage, read> inp: array<f32>;
@group(0) @binding(1) var<storage, read_write> outp: array<f32>;
@compute @workgroup_size(1)
fn main() {
  let a = inp[0]; let b = inp[1]; let c = inp[2];
  outp[0] = fma(a, b, c);
  outp[1] = a * b + c;
  outp[2] = inp[3] * inp[3];        // product into denormal range
  outp[3] = inp[4] * inp[5];        // denormal input times 2^30
  outp[4] = inp[4];                 // denormal passthrough
  outp[5] = inp[6] / inp[7];        // division
  outp[6] = sqrt(inp[7]);
}
"#;
    let m = dev.create_shader_module(wgpu::ShaderModuleDescriptor { label: None, source: wgpu::ShaderSource::Wgsl(src.into()) });
    let p = dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor { label: None, layout: None, module: &m, entry_point: Some("main"), compilation_options: Default::default(), cache: None });
    let a = 1.0f32 + 2f32.powi(-12);
    let inp: [f32; 8] = [a, a, -1.0, 2f32.powi(-70), f32::from_bits(0x200), 2f32.powi(30), 1.0, 3.0];
    let ib = dev.create_buffer_init(&wgpu::util::BufferInitDescriptor { label: None, contents: bytemuck::cast_slice(&inp), usage: wgpu::BufferUsages::STORAGE });
    let ob = dev.create_buffer(&wgpu::BufferDescriptor { label: None, size: 32, usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC, mapped_at_creation: false });
    let rb = dev.create_buffer(&wgpu::BufferDescriptor { label: None, size: 32, usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST, mapped_at_creation: false });
    let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor { label: None, layout: &p.get_bind_group_layout(0), entries: &[
        wgpu::BindGroupEntry { binding: 0, resource: ib.as_entire_binding() }, wgpu::BindGroupEntry { binding: 1, resource: ob.as_entire_binding() }] });
    let mut enc = dev.create_command_encoder(&Default::default());
    { let mut cp = enc.begin_compute_pass(&Default::default()); cp.set_pipeline(&p); cp.set_bind_group(0, &bg, &[]); cp.dispatch_workgroups(1,1,1); }
    enc.copy_buffer_to_buffer(&ob, 0, &rb, 0, 32);
    q.submit([enc.finish()]);
    rb.slice(..).map_async(wgpu::MapMode::Read, |_| {});
    dev.poll(wgpu::PollType::wait_indefinitely()).unwrap();
    let out: Vec<f32> = bytemuck::cast_slice(&rb.slice(..).get_mapped_range().unwrap()).to_vec();
    println!("gpu fma      {:e} bits {:08x}", out[0], out[0].to_bits());
    println!("cpu mul_add  {:e} bits {:08x}", a.mul_add(a, -1.0), a.mul_add(a, -1.0).to_bits());
    println!("gpu a*b+c    {:e}   cpu {:e}", out[1], a * a - 1.0);
    println!("denorm product {:e} (cpu {:e}); denorm input*2^30 {:e} (cpu {:e}); passthrough bits {:08x}", out[2], inp[3]*inp[3], out[3], inp[4]*inp[5], out[4].to_bits());
    println!("div {:08x} cpu {:08x}; sqrt {:08x} cpu {:08x}", out[5].to_bits(), (1.0f32/3.0).to_bits(), out[6].to_bits(), 3f32.sqrt().to_bits());
}
