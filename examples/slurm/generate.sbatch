#!/bin/bash
# Dataset generation as a Slurm job array: array task K of M simulates the shards
# i with i % M == K into its own part directory, OUT/part-K; merge.sbatch joins them.
#
#   examples/slurm/submit dataset             # both steps, logs/ created (README.md)
#
# or by hand, from the directory the outputs should go to:
#
#   mkdir -p logs      # Slurm opens --output before the script runs
#   N=100000 PRESET=fast sbatch --array=0-15 examples/slurm/generate.sbatch
#   N=100000 PRESET=fast sbatch --dependency=afterok:<jobid> examples/slurm/merge.sbatch
#
# Every task draws its parameters from (seed, sample index), so the parts never overlap
# and their merge equals a single-machine run byte for byte. A task that is cancelled,
# killed or pre-empted resumes from its last complete shard when resubmitted (the same
# command, the same OUT); its log says how many shards were resumed.
#
# Environment: N, SEED, PRESET, OUT, SHARD_SIZE (as `cardiotwin dataset generate`),
# CARDIOTWIN (the binary; default: cardiotwin on PATH), PARTS (the array size; default
# the array's own, set it when resubmitting some of the tasks, e.g. --array=5).
#
# The cluster's settings, the one place to edit them (or override any of them on the
# sbatch command line). --cpus-per-task becomes --jobs, the simulations run at once;
# 2 schedules on any node, a cluster node usually takes 16 to 128.
#SBATCH --job-name=cardiotwin-dataset
#SBATCH --cpus-per-task=2
#SBATCH --time=12:00:00
#SBATCH --output=logs/%x-%A_%a.out
#SBATCH --open-mode=append
#SBATCH --requeue
# Often needed as well: --partition=..., --account=..., --mem-per-cpu=...
set -euo pipefail

CARDIOTWIN=${CARDIOTWIN:-$(command -v cardiotwin || true)}
if [ -z "$CARDIOTWIN" ] || [ ! -x "$CARDIOTWIN" ]; then
  echo "error: cardiotwin not found: put it on PATH or set CARDIOTWIN=/path/to/cardiotwin" >&2
  exit 1
fi
: "${SLURM_ARRAY_TASK_ID:?submit as a job array: sbatch --array=0-(M-1) generate.sbatch}"
N=${N:-100000}
SEED=${SEED:-0}
PRESET=${PRESET:-fast}
SHARD_SIZE=${SHARD_SIZE:-256}
PARTS=${PARTS:-${SLURM_ARRAY_TASK_COUNT}}
OUT=${OUT:-datasets/${PRESET}-n${N}-s${SEED}}
if [ "$SLURM_ARRAY_TASK_ID" -ge "$PARTS" ]; then
  echo "error: array task $SLURM_ARRAY_TASK_ID is not a part of PARTS=$PARTS (0..$((PARTS - 1)))" >&2
  exit 1
fi
# The simulator's threads are capped at the CPUs Slurm gave the task, also on nodes
# that do not bind tasks to their CPUs.
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}

echo "cardiotwin-dataset: part $SLURM_ARRAY_TASK_ID/$PARTS of N=$N preset=$PRESET seed=$SEED into $OUT on $(hostname) with $RAYON_NUM_THREADS CPUs"
# srun makes the simulation a job step (accounted, signalled on scancel); its exit
# status is the script's, so a failed part is FAILED and afterok holds the merge back.
srun "$CARDIOTWIN" dataset generate \
  --n "$N" --seed "$SEED" --preset "$PRESET" --shard-size "$SHARD_SIZE" \
  --shard "${SLURM_ARRAY_TASK_ID}/${PARTS}" \
  --jobs "$RAYON_NUM_THREADS" \
  --out "${OUT}/part-${SLURM_ARRAY_TASK_ID}"
