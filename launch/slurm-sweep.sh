#!/usr/bin/env bash
# A Slurm job array that spreads one sweep over M tasks, then merges them.
#
#   sbatch --array=1-32 launch/slurm-sweep.sh experiments/fig4.toml runs/fig4
#   # when every task has ended:
#   ./target/release/coordinator merge --out runs/fig4 runs/fig4-shard-*
#   ./target/release/coordinator report runs/fig4
#
# Each task runs the SLURM_ARRAY_TASK_ID-th of SLURM_ARRAY_TASK_COUNT shards into its
# own folder with one job per allocated core; a task that is requeued or rerun
# resumes where it stopped. Submit it from the repository's root (or set
# COORDINATOR to the coordinator binary); --cpus-per-task on the sbatch command
# line overrides the 8 below. launch/slurm-local.sh starts a one-node Slurm here
# to try it.
#SBATCH --job-name=swarm-sweep
#SBATCH --cpus-per-task=8
#SBATCH --time=24:00:00
set -euo pipefail
experiment=${1:?usage: slurm-sweep.sh EXPERIMENT.toml OUT_PREFIX}
prefix=${2:?usage: slurm-sweep.sh EXPERIMENT.toml OUT_PREFIX}
k=${SLURM_ARRAY_TASK_ID:?run this with sbatch --array=1-M}
m=${SLURM_ARRAY_TASK_COUNT:?run this with sbatch --array=1-M}
exec "${COORDINATOR:-./target/release/coordinator}" sweep "$experiment" \
  --shard "$k/$m" --jobs "${SLURM_CPUS_PER_TASK:-1}" --out "$prefix-shard-$k" --quiet
