#!/bin/bash
# Evaluates every model of a run trained by train.sbatch on the held-out test set and
# writes the report (EVAL/report.md, metrics.json, summary.json, summary.csv,
# figures). Submit it with --dependency=afterok:<train array job id>. It fails when a
# model of the run is missing, so a finished evaluation covers the whole run.
#
# Environment: RUN, CONFIG (as for train.sbatch, from which RUN's default follows),
# EVAL (default RUN-eval), SAMPLES (posterior draws per test case; default 1000),
# EVAL_SEED (sampling seed; default 0), MAX_TEST (optional: only the first test
# cases), CARDIOTWIN.
#SBATCH --job-name=cardiotwin-evaluate
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
#SBATCH --output=logs/%x-%j.out
# Often needed as well: --partition=..., --account=..., --mem-per-cpu=...
set -euo pipefail

CARDIOTWIN=${CARDIOTWIN:-$(command -v cardiotwin || true)}
if [ -z "$CARDIOTWIN" ] || [ ! -x "$CARDIOTWIN" ]; then
  echo "error: cardiotwin not found: put it on PATH or set CARDIOTWIN=/path/to/cardiotwin" >&2
  exit 1
fi
CONFIG=${CONFIG:-paper}
RUN=${RUN:-runs/$(basename "$CONFIG" .toml)}
EVAL=${EVAL:-${RUN%/}-eval}
SAMPLES=${SAMPLES:-1000}
EVAL_SEED=${EVAL_SEED:-0}
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
limit=()
if [ -n "${MAX_TEST:-}" ]; then limit=(--max-test "$MAX_TEST"); fi
if [ ! -f "$RUN/run.json" ]; then
  echo "error: $RUN/run.json is missing: not a run directory of cardiotwin train" >&2
  exit 1
fi

echo "cardiotwin-evaluate: $RUN into $EVAL ($SAMPLES draws per case, seed $EVAL_SEED) on $(hostname)"
"$CARDIOTWIN" evaluate --run "$RUN" --out "$EVAL" \
  --samples "$SAMPLES" --seed "$EVAL_SEED" "${limit[@]}" --quiet
# evaluate lists, and skips, models of run.json that are not trained; a run with a
# failed or never-run task must not pass for a complete one.
if ! grep -q '"missing": \[\]' "$EVAL/summary.json"; then
  echo "error: models of $RUN are missing (see \"missing\" in $EVAL/summary.json); resubmit train.sbatch for them, then evaluate again" >&2
  exit 1
fi
echo "cardiotwin-evaluate: report $EVAL/report.md"
