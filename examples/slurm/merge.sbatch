#!/bin/bash
# Merges the parts written by generate.sbatch into OUT/merged and verifies it (every
# checksum); submit it with --dependency=afterok:<array job id>, as `submit dataset`
# does, so that it runs only once every part has finished.
#
# Environment: N, SEED, PRESET, OUT (the same as for generate.sbatch, from which OUT's
# default follows), CARDIOTWIN.
#SBATCH --job-name=cardiotwin-merge
#SBATCH --cpus-per-task=1
#SBATCH --time=01:00:00
#SBATCH --output=logs/%x-%j.out
set -euo pipefail

CARDIOTWIN=${CARDIOTWIN:-$(command -v cardiotwin || true)}
if [ -z "$CARDIOTWIN" ] || [ ! -x "$CARDIOTWIN" ]; then
  echo "error: cardiotwin not found: put it on PATH or set CARDIOTWIN=/path/to/cardiotwin" >&2
  exit 1
fi
N=${N:-100000}
SEED=${SEED:-0}
PRESET=${PRESET:-fast}
OUT=${OUT:-datasets/${PRESET}-n${N}-s${SEED}}

shopt -s nullglob
parts=("$OUT"/part-*)
if [ ${#parts[@]} -eq 0 ]; then
  echo "error: no parts in $OUT (expected $OUT/part-0 ... from generate.sbatch)" >&2
  exit 1
fi
if [ -e "$OUT/merged" ]; then
  echo "error: $OUT/merged exists already; remove it to merge again" >&2
  exit 1
fi
# Merged next to its final place and renamed only when complete: a part that is missing
# or unfinished fails this job and leaves no half dataset that a rerun would refuse.
tmp="$OUT/merged.partial-${SLURM_JOB_ID:-$$}"
rm -rf "$tmp"
summary=$("$CARDIOTWIN" dataset merge "${parts[@]}" --out "$tmp")
echo "${summary/#"$tmp"/$OUT/merged}"
case "$summary" in
  *incomplete*)
    rm -rf "$tmp"
    echo "error: the parts in $OUT do not hold every shard; resubmit the array (finished parts resume in seconds), then merge again" >&2
    exit 1
    ;;
esac
mv "$tmp" "$OUT/merged"
"$CARDIOTWIN" dataset info "$OUT/merged"
echo "cardiotwin-merge: $OUT/merged is complete"
