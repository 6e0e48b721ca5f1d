#!/usr/bin/env bash
# A sweep as a Slurm job array: task K of N runs shard K/N into the same output
# folder (point files do not collide), resumable if the task is requeued.
#   SWEEP=sweeps/map.toml OUT=out/map sbatch --array=1-8 scripts/slurm/sweep-array.sbatch
#   ecocam merge --sweep sweeps/map.toml out/map        # after the array: checks and assembles
#SBATCH --job-name=ecocam-sweep
#SBATCH --cpus-per-task=2
#SBATCH --output=ecocam-sweep-%A_%a.log
set -euo pipefail
: "${SWEEP:?set SWEEP to the sweep file}" "${OUT:?set OUT to the output folder}"
ECOCAM=${ECOCAM:-ecocam}
"$ECOCAM" sweep "$SWEEP" --out "$OUT" --shard "${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}" --resume --quiet
