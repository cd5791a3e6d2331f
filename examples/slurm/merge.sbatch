#!/bin/bash
# Merges the parts written by generate.sbatch into one dataset and verifies it.
#SBATCH --job-name=cardiotwin-merge
#SBATCH --cpus-per-task=1
#SBATCH --time=01:00:00
#SBATCH --output=logs/%x-%j.out
set -euo pipefail

N=${N:-100000}
SEED=${SEED:-0}
PRESET=${PRESET:-fast}
OUT=${OUT:-datasets/${PRESET}-n${N}-s${SEED}}

cardiotwin dataset merge "${OUT}"/part-* --out "${OUT}/merged"
cardiotwin dataset info "${OUT}/merged"
