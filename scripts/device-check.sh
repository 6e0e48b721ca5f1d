#!/usr/bin/env bash
# One prepared check on a machine with a real GPU (see README, "Real GPU hardware").
# Expects the release binary and benches built on the development machine and
# carried along (target/release/ecocam, target/release/deps/batch-*), and the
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
# 2. The same without the NoContraction SPIR-V path, to see what the driver does with plain WGSL.
ECOCAM_NO_PASSTHROUGH=1 "$bin" doctor --candidates 1024 >"$out/doctor-wgsl.txt" 2>&1
# 3. Throughput: the criterion benchmark of the batch backends.
bench=$(ls target/release/deps/batch-* 2>/dev/null | grep -v '\.d$' | head -1)
if [ -n "$bench" ]; then
  "$bench" --bench 'candidates/' >"$out/bench.txt" 2>&1
fi
cat "$out/gpu.txt" "$out/doctor.txt" "$out/doctor-wgsl.txt"
grep -E "time:|thrpt:|candidates/" "$out/bench.txt" 2>/dev/null
