#!/bin/bash
# Training as a Slurm job array: every (combination, seed) model of a run is one array
# task, all writing into one run directory; evaluate.sbatch, submitted with
# --dependency=afterok:<array job id>, evaluates them and writes the report.
#
#   examples/slurm/submit train               # both steps, logs/ created (README.md)
#
# or by hand (7 combinations of PPG, APW and BCG × SEEDS models, so --array=0-6 for
# one seed):
#
#   mkdir -p logs
#   DATASET=datasets/fast-n100000-s0/merged sbatch --array=0-6 examples/slurm/train.sbatch
#   DATASET=datasets/fast-n100000-s0/merged sbatch --dependency=afterok:<jobid> examples/slurm/evaluate.sbatch
#
# Task K of M runs `cardiotwin train --shard K/M`, which trains the models i with
# i % M == K (combination by combination, seed by seed, in the report's order); an
# array smaller than the number of models gives each task several, one larger is
# refused. The run directory ends up as one `cardiotwin train --combos COMBOS --seeds
# SEEDS` would leave it: the same models, losses and metrics. A cancelled or requeued
# task resumes its model from the last checkpoint when resubmitted.
#
# Environment: DATASET (required), RUN (run directory; default runs/CONFIG), CONFIG
# (paper, quick, device or a TOML file; default paper), COMBOS (default all), SEEDS
# (default 1), MAX_EPOCHS (optional cap), CARDIOTWIN, PARTS (the array size; default
# the array's own, set it when resubmitting some of the tasks).
#
# The cluster's settings, the one place to edit them (or override any of them on the
# sbatch command line). --cpus-per-task becomes --jobs and the threads of the model;
# 2 schedules on any node.
#SBATCH --job-name=cardiotwin-train
#SBATCH --cpus-per-task=2
#SBATCH --time=24:00:00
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
: "${SLURM_ARRAY_TASK_ID:?submit as a job array: sbatch --array=0-(M-1) train.sbatch}"
: "${DATASET:?set DATASET to the dataset directory (e.g. OUT/merged of merge.sbatch)}"
CONFIG=${CONFIG:-paper}
RUN=${RUN:-runs/$(basename "$CONFIG" .toml)}
COMBOS=${COMBOS:-all}
SEEDS=${SEEDS:-1}
PARTS=${PARTS:-${SLURM_ARRAY_TASK_COUNT}}
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
epochs=()
if [ -n "${MAX_EPOCHS:-}" ]; then epochs=(--max-epochs "$MAX_EPOCHS"); fi

echo "cardiotwin-train: part $SLURM_ARRAY_TASK_ID/$PARTS of combos=$COMBOS seeds=$SEEDS config=$CONFIG on $DATASET into $RUN on $(hostname) with $RAYON_NUM_THREADS CPUs"
# The exit status is cardiotwin's: a model that fails to train fails its task, and
# afterok keeps the evaluation from running on a partial run.
srun "$CARDIOTWIN" train \
  --dataset "$DATASET" --config "$CONFIG" --combos "$COMBOS" --seeds "$SEEDS" "${epochs[@]}" \
  --shard "${SLURM_ARRAY_TASK_ID}/${PARTS}" \
  --jobs "$RAYON_NUM_THREADS" --quiet \
  --out "$RUN"
