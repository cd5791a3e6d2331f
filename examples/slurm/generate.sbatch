#!/bin/bash
# Dataset generation as a Slurm job array: each array task writes its own part
# (shards i with i % M == K) and the parts are merged afterwards.
#
#   sbatch --array=0-15 examples/slurm/generate.sbatch      # 16 parts
#   sbatch --dependency=afterok:<jobid> examples/slurm/merge.sbatch
#
# Every task draws its parameters from (seed, sample index), so the parts never overlap
# and their union equals a single-machine run byte for byte. A task that is killed or
# pre-empted resumes where it stopped when resubmitted (same command, same --out).
#SBATCH --job-name=cardiotwin-dataset
#SBATCH --cpus-per-task=16
#SBATCH --time=12:00:00
#SBATCH --output=logs/%x-%A_%a.out
#SBATCH --requeue
set -euo pipefail

N=${N:-100000}
SEED=${SEED:-0}
PRESET=${PRESET:-fast}
PARTS=${SLURM_ARRAY_TASK_COUNT:?submit with --array=0-(M-1)}
OUT=${OUT:-datasets/${PRESET}-n${N}-s${SEED}}

srun cardiotwin dataset generate \
  --n "$N" --seed "$SEED" --preset "$PRESET" \
  --shard "${SLURM_ARRAY_TASK_ID}/${PARTS}" \
  --jobs "${SLURM_CPUS_PER_TASK}" \
  --out "${OUT}/part-${SLURM_ARRAY_TASK_ID}"
