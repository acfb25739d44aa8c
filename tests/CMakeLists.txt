# Cross-folder and end-to-end tests (CLI, MPI, faults). Unit tests live beside the code they test.
rdvo_add_test(cli_test SOURCES cli_test.cc LIBS rdvo_common)

# Real single-node Slurm running both sbatch files (cluster/slurm_test.sh; exit 77 = Slurm absent).
add_test(NAME cluster_slurm COMMAND bash ${CMAKE_SOURCE_DIR}/cluster/slurm_test.sh $<TARGET_FILE:rdvo>)
set_tests_properties(cluster_slurm PROPERTIES LABELS cluster TIMEOUT 1500 SKIP_RETURN_CODE 77)
