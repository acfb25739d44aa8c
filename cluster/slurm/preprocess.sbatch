#!/bin/bash
# rdvo preprocessing as a Slurm job array: task i of n takes a disjoint part of the drives
# (rdvo preprocess --task-index i --task-count n). Submit with cluster/slurm/submit_preprocess.sh, which
# also submits the merge step (this same file with RDVO_STAGE=merge) with an afterok dependency.
#
# Environment (all optional except RDVO_PREPROCESS_ARGS and RDVO_OUT):
#   RDVO_BIN              path of the rdvo binary (default: rdvo on PATH)
#   RDVO_PREPROCESS_ARGS  the input flags, e.g. "--kitti-raw /data/kitti_raw --camera both"
#   RDVO_OUT              output folder (shards + manifest.json)
#   RDVO_STAGE            "array" (default) or "merge"
#   HDF5_USE_FILE_LOCKING FALSE where RDVO_OUT's file system refuses file locks (NFS without lockd, Cray
#                         DVS): the shard writer takes HDF5's lock where it can, skips it where flock() is
#                         not implemented (Lustre without flock), and otherwise stops with an error that
#                         says to set this (preprocess/hdf5_access.h). sbatch passes it on from your shell.
#SBATCH --job-name=rdvo-preprocess
#SBATCH --cpus-per-task=2
#SBATCH --output=rdvo-preprocess-%A_%a.out
set -euo pipefail
RDVO_BIN=${RDVO_BIN:-rdvo}
: "${RDVO_OUT:?set RDVO_OUT to the output folder}"
stage=${RDVO_STAGE:-array}
if [ "$stage" = merge ]; then
  exec "$RDVO_BIN" preprocess --merge-manifests --out "$RDVO_OUT"
fi
: "${RDVO_PREPROCESS_ARGS:?set RDVO_PREPROCESS_ARGS to the input flags}"
index=${SLURM_ARRAY_TASK_ID:-0}
count=${SLURM_ARRAY_TASK_COUNT:-1}
# shellcheck disable=SC2086  # the input flags are meant to be split into words
exec "$RDVO_BIN" preprocess $RDVO_PREPROCESS_ARGS --out "$RDVO_OUT" \
  --task-index "$index" --task-count "$count" --jobs "${SLURM_CPUS_PER_TASK:-1}"
