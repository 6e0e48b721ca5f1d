//! WGSL → SPIR-V with every float operation marked `NoContraction`.
//!
//! WGSL cannot say "compute exactly this": naga emits plain SPIR-V, and a
//! driver may then fuse `a*b + c` or reassociate (Mesa's NIR factors
//! `a*b + a*c` into `a*(b + c)` for operations not marked exact). SPIR-V's
//! `NoContraction` decoration forbids both, so the kernel is compiled here
//! with naga and decorated, then loaded as a passthrough module where the
//! adapter allows it.

use crate::error::{Error, Result};

const OP_EXT_INST: u32 = 12;
const OP_DECORATE: u32 = 71;
const NO_CONTRACTION: u32 = 42;
/// Float arithmetic whose result id takes the decoration.
const FLOAT_OPS: [u32; 8] = [127, 129, 131, 133, 136, 140, 141, 142]; // FNegate FAdd FSub FMul FDiv FRem FMod VectorTimesScalar
/// GLSL.std.450 `Fma`.
const GLSL_FMA: u32 = 50;
/// Sections before the types: capabilities … debug names, annotations.
const PREAMBLE_OPS: [u32; 24] = [17, 10, 11, 14, 15, 16, 331, 7, 4, 3, 2, 5, 6, 330, 71, 72, 73, 74, 75, 332, 5632, 5633, 8, 317];

/// Compile WGSL to SPIR-V (naga, with its bounds checks) and decorate it;
/// only the compute entry point `entry` is written, its bindings renumbered
/// for a pipeline layout of the bindings `layout` (`renumber_bindings`).
pub fn compile(wgsl: &str, name: &str, entry: &str, layout: &[u32]) -> Result<Vec<u32>> {
    let module = naga::front::wgsl::parse_str(wgsl).map_err(|e| Error::Device(format!("{name}: {}", e.emit_to_string(wgsl))))?;
    let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
        .validate(&module)
        .map_err(|e| Error::Device(format!("{name}: {}", e.emit_to_string(wgsl))))?;
    let policy = naga::proc::BoundsCheckPolicy::Restrict;
    let options = naga::back::spv::Options {
        lang_version: (1, 3),
        flags: naga::back::spv::WriterFlags::empty(),
        bounds_check_policies: naga::proc::BoundsCheckPolicies { index: policy, buffer: policy, image_load: policy, binding_array: policy },
        ..Default::default()
    };
    let pipeline = naga::back::spv::PipelineOptions { shader_stage: naga::ShaderStage::Compute, entry_point: entry.to_string() };
    let words = naga::back::spv::write_vec(&module, &info, &options, Some(&pipeline)).map_err(|e| Error::Device(format!("{name}: {e}")))?;
    Ok(renumber_bindings(&no_contraction(&words), layout))
}

/// `OpDecorate %v Binding N` → the rank of `N` among `layout`'s bindings.
/// wgpu's Vulkan backend numbers a layout's descriptors 0, 1, 2, … in the
/// order of their binding numbers and remaps its own shaders to match; a
/// passthrough module must carry those numbers itself (measured: `bus_cycle`,
/// whose layout skips bindings, wrote nothing until renumbered). A layout of
/// the bindings 0, 1, … changes nothing.
pub fn renumber_bindings(words: &[u32], layout: &[u32]) -> Vec<u32> {
    const BINDING: u32 = 33;
    let mut sorted = layout.to_vec();
    sorted.sort_unstable();
    let mut out = words.to_vec();
    let mut i = 5;
    while i < out.len() {
        let (count, op) = ((out[i] >> 16) as usize, out[i] & 0xFFFF);
        if count == 0 {
            break;
        }
        if op == OP_DECORATE && count == 4 && out[i + 2] == BINDING {
            if let Ok(rank) = sorted.binary_search(&out[i + 3]) {
                out[i + 3] = rank as u32;
            }
        }
        i += count;
    }
    out
}

/// Add `OpDecorate %r NoContraction` for the result of every float operation.
pub fn no_contraction(words: &[u32]) -> Vec<u32> {
    let mut glsl_set = None;
    let mut ids = vec![];
    let mut insert_at = None;
    let mut i = 5;
    while i < words.len() {
        let (count, op) = ((words[i] >> 16) as usize, words[i] & 0xFFFF);
        if count == 0 {
            break;
        }
        if op == 11 {
            // OpExtInstImport %id "GLSL.std.450"
            let name: Vec<u8> = words[i + 2..i + count].iter().flat_map(|w| w.to_le_bytes()).take_while(|b| *b != 0).collect();
            if name == b"GLSL.std.450" {
                glsl_set = Some(words[i + 1]);
            }
        }
        if insert_at.is_none() && !PREAMBLE_OPS.contains(&op) {
            insert_at = Some(i);
        }
        if FLOAT_OPS.contains(&op) && count >= 3 {
            ids.push(words[i + 2]);
        }
        if op == OP_EXT_INST && count >= 5 && Some(words[i + 3]) == glsl_set && words[i + 4] == GLSL_FMA {
            ids.push(words[i + 2]);
        }
        i += count;
    }
    let at = insert_at.unwrap_or(words.len());
    let mut out = Vec::with_capacity(words.len() + 3 * ids.len());
    out.extend_from_slice(&words[..at]);
    for id in ids {
        out.extend_from_slice(&[(3 << 16) | OP_DECORATE, id, NO_CONTRACTION]);
    }
    out.extend_from_slice(&words[at..]);
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn kernel_compiles_and_every_float_op_is_decorated() {
        let w = super::compile(
            concat!(include_str!("../../shaders/arith.wgsl"), include_str!("../../shaders/cycle.wgsl")),
            "cycle.wgsl",
            "cycle",
            &[0, 1, 2, 3, 4, 5, 6, 7],
        )
        .unwrap();
        assert_eq!(w[0], 0x0723_0203, "SPIR-V magic");
        let mut decorated = 0;
        let mut float_ops = 0;
        let mut i = 5;
        while i < w.len() {
            let (n, op) = ((w[i] >> 16) as usize, w[i] & 0xFFFF);
            if op == super::OP_DECORATE && w[i + 2] == super::NO_CONTRACTION {
                decorated += 1;
            }
            if super::FLOAT_OPS.contains(&op) {
                float_ops += 1;
            }
            i += n;
        }
        assert!(float_ops > 50, "{float_ops}");
        assert!(decorated > float_ops, "{decorated} decorations for {float_ops} float ops (plus fma)");
    }
}
