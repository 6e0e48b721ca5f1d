#!/usr/bin/env bash
# One prepared check on a machine with a real GPU (see docs/kernel.md, "Real GPU hardware").
# Expects the release binary, benches and library tests built on the development
# machine and carried along (target/release/ecocam, target/release/deps/batch-*,
# target/release/deps/ecocam-*), and the
# Vulkan loader packages in .gl/ when the machine has none. Writes everything
# it measures under ${OUT:-./device-out}.
set -uo pipefail
cd "$(dirname "$0")/.."
out=${OUT:-./device-out}
mkdir -p "$out"
if ! ldconfig -p | grep -q libvulkan; then
  for f in .gl/*.deb; do dpkg -x "$f" /; done
  ldconfig
fi
if [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ]; then
  export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
fi
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv >"$out/gpu.txt" 2>&1
bin=./target/release/ecocam
# 1. Bit equality CPU vs GPU and accuracy vs f64 on 4096 random candidates.
ECOCAM_REQUIRE_GPU=1 "$bin" doctor --candidates 4096 --json >"$out/doctor.json" 2>"$out/doctor.err"
echo "doctor exit code $?" >>"$out/doctor.err"
"$bin" doctor --candidates 4096 >"$out/doctor.txt" 2>&1
# 1b. The same bits with the batch in double-buffered chunks of 1 000.
ECOCAM_GPU_CHUNK=1000 "$bin" doctor --candidates 4096 >"$out/doctor-chunked.txt" 2>&1
# 2. The same without the NoContraction SPIR-V path, to see what the driver does with plain WGSL.
ECOCAM_NO_PASSTHROUGH=1 "$bin" doctor --candidates 1024 >"$out/doctor-wgsl.txt" 2>&1
# 3. Throughput: the criterion benchmark of the batch backends.
bench=$(ls target/release/deps/batch-* 2>/dev/null | grep -v '\.d$' | head -1)
if [ -n "$bench" ]; then
  "$bench" --bench 'candidates/' >"$out/bench.txt" 2>&1
  # 3b. The GPU host: 2^19 laws built, run and decoded as one call and as two double-buffered chunks.
  "$bench" --bench 'gpu_host/' >>"$out/bench.txt" 2>&1
fi
# 4. The GPU host: a design sweep (4 machines, mixed in every batch call) with
#    the SQP of its points in lockstep, against the same on the CPU; the two
#    results must agree to f32 accuracy, the times go in docs/benchmarks.md.
sw=sweeps/tiny-design.toml
{ /usr/bin/time -f "gpu sweep %e s" "$bin" sweep "$sw" --backend gpu --out "$out/td-gpu" --quiet
  /usr/bin/time -f "cpu sweep %e s (the CPU model: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2))" "$bin" sweep "$sw" --backend cpu --out "$out/td-cpu" --quiet
} >"$out/sweep.txt" 2>&1
# 6. A chained sweep (one row of map.toml, 4 strokes) on the GPU and the CPU.
sed -e 's/^rpm = .*/rpm = [900.0]/' -e 's/^stroke_deg = .*/stroke_deg = { from = 20.0, to = 66.66666666666667, steps = 4 }/' -e "s#\"reference/#\"$PWD/sweeps/reference/#" sweeps/map.toml >"$out/map-row.toml"
{ /usr/bin/time -f "gpu chained map row %e s" "$bin" sweep "$out/map-row.toml" --backend gpu --out "$out/row-gpu" --quiet
  /usr/bin/time -f "cpu chained map row %e s" "$bin" sweep "$out/map-row.toml" --backend cpu --out "$out/row-cpu" --quiet
} >>"$out/sweep.txt" 2>&1
# 5. The CPU kernel's lane widths on this machine's CPU (AVX-512 where present):
#    the lane operations of every width and the AVX-512F start-up check, from
#    the library's unit-test binary (`cargo test --release --lib --no-run`),
#    then doctor's widths.
grep -m1 -o 'avx512[a-z]*' /proc/cpuinfo | head -1 >"$out/lanes-tests.txt" 2>&1
for t in target/release/deps/ecocam-*; do
  case "$t" in *.d) continue ;; esac
  if [ -x "$t" ] && "$t" --list 2>/dev/null | grep -q every_lane_width; then
    "$t" --nocapture lanes::tests runner::tests >>"$out/lanes-tests.txt" 2>&1
    break
  fi
done
"$bin" doctor --candidates 512 --json 2>/dev/null | python3 -c 'import json,sys; d=json.load(sys.stdin)["cpu"]; print(d["model"], d["lanes"], d["path"], "avx512 check:", d["avx512"]); [print(w) for w in d["widths"]]' >"$out/lanes.txt" 2>&1
"$bin" doctor --candidates 512 --lanes 16 >>"$out/lanes.txt" 2>&1
cat "$out/gpu.txt" "$out/doctor.txt" "$out/doctor-chunked.txt" "$out/doctor-wgsl.txt" "$out/sweep.txt" "$out/lanes.txt" "$out/lanes-tests.txt"
grep -E "time:|thrpt:|candidates/" "$out/bench.txt" 2>/dev/null
