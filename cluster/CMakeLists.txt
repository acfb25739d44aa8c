# The launch line of cluster/slurm/train.sbatch for simulated multi-node allocations (RDVO_DRY_RUN=1), and
# run for real by mpirun on this machine with a stand-in binary: rank counts, --map-by/--bind-to, threads
# (cluster/train_sbatch_test.sh; needs no Slurm, a few seconds). The Slurm end-to-end test is tests/'s
# cluster_slurm.
rdvo_scaled_timeout(train_sbatch_timeout 120)
add_test(NAME cluster_train_sbatch COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/train_sbatch_test.sh)
set_tests_properties(cluster_train_sbatch PROPERTIES LABELS "cluster;slurm" TIMEOUT ${train_sbatch_timeout}
  ENVIRONMENT "OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1")
