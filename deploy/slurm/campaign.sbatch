#!/bin/bash
# A campaign as a Slurm job array: one task per shard, results on the cluster file system.
#
#   jid=$(sbatch --parsable deploy/slurm/campaign.sbatch fixtures/campaigns/bucket_faults.toml)
#   sbatch --dependency=afterany:$jid --wrap \
#     "target/release/hil campaign merge $SCRATCH/hil/bucket_faults --out $SCRATCH/hil/bucket_faults"
#
# Run from the repository with release binaries built (cargo build --release --bins), or
# name the binary in HIL_BIN (sbatch passes the environment on).
# `--shard env` reads SLURM_ARRAY_TASK_ID (made 0-based with SLURM_ARRAY_TASK_MIN) and
# SLURM_ARRAY_TASK_COUNT. A task exits 0 when its runs were carried out, whatever their
# verdicts (the merge's exit code is the verdict); a requeued task resumes.
#SBATCH --job-name=hil-campaign
#SBATCH --array=0-3
#SBATCH --cpus-per-task=2
#SBATCH --mem=2G
#SBATCH --time=02:00:00
#SBATCH --requeue
#SBATCH --output=hil-campaign-%A_%a.out
set -euo pipefail
campaign=${1:?usage: sbatch campaign.sbatch CAMPAIGN.toml [OUT_DIR]}
name=$(basename "$campaign" .toml)
out=${2:-${SCRATCH:-$HOME/scratch}/hil/$name}
exec "${HIL_BIN:-target/release/hil}" campaign "$campaign" --shard env -j "$SLURM_CPUS_PER_TASK" --out "$out"
