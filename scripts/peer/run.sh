#!/usr/bin/env bash
# The JAX/XLA peer beside the CPU batch on this machine (issue 12): exports the
# kernel's inputs, checks the peer against the kernel and the f64 reference,
# then times the peer as the issue measured it (one pinned single-threaded
# process per core, batch 4096) and the kernel (`cargo bench`, all cores).
# Needs PyPI for jax[cpu] (installed into a venv under target/). Not run by CI.
set -euo pipefail
cd "$(dirname "$0")/../.."
venv=target/peer-venv dir=target/peer
[ -x $venv/bin/python ] || { python3 -m venv $venv && $venv/bin/pip install -q "jax[cpu]" numpy; }
cargo run -q --release --example peer_export -- $dir 256
export XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
field() { grep -m1 "^$1" /proc/cpuinfo | cut -d: -f2 | xargs; }
echo "CPU: $(field 'model name'), family $(field 'cpu family') model $(field 'model'), $(nproc) cores, avx512f: $(grep -qw avx512f /proc/cpuinfo && echo yes || echo no), jax $($venv/bin/python -c 'import jax; print(jax.__version__)')"
$venv/bin/python scripts/peer/jax_peer.py $dir --check
pids=()
for c in $(seq 0 $(($(nproc) - 1))); do
  taskset -c $c $venv/bin/python scripts/peer/jax_peer.py $dir --batch 4096 --repeat 3 > $dir/time.$c.json & pids+=($!)
done
wait "${pids[@]}"
$venv/bin/python - $dir <<'PY'
import glob, json, sys
r = [json.load(open(f)) for f in sorted(glob.glob(sys.argv[1] + "/time.*.json"))]
print("JAX peer: " + " + ".join(f"{x['candidates_per_s']:.0f}" for x in r) + f" = {sum(x['candidates_per_s'] for x in r):.0f} candidates/s")
PY
cargo bench -q --bench batch -- 'candidates/cpu_batch_lanes' 2>&1 | grep -E '^candidates/|thrpt:' | grep -v '%'
