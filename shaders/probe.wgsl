// Arithmetic probe run once per adapter (src/sim/gpu.rs): does `fma` fuse
// (one rounding), and are denormal results flushed to zero?
@group(0) @binding(0) var<storage, read> inp: array<f32>;
@group(0) @binding(1) var<storage, read_write> outp: array<f32>;

@compute @workgroup_size(1)
fn main() {
    outp[0] = fma(inp[0], inp[0], inp[1]);
    outp[1] = inp[2] * inp[2];
    outp[2] = 0.0;
    outp[3] = 0.0;
}
