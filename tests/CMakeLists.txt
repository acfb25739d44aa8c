# Cross-folder and end-to-end tests (CLI, MPI, faults). Unit tests live beside the code they test.
rdvo_add_test(cli_test SOURCES cli_test.cc LIBS rdvo_common)
rdvo_add_test(skip_report_test SOURCES skip_report_test.cc LIBS rdvo_common TIMEOUT 60)
# `rdvo demo` reduced to seconds, its report checked against the files it wrote (tests/demo_test.cc).
rdvo_add_test(demo_test SOURCES demo_test.cc LIBS rdvo_common opencv_core opencv_imgcodecs LABELS demo TIMEOUT 300)
target_include_directories(demo_test PRIVATE ${OpenCV_INCLUDE_DIRS})
# `rdvo export --format onnx|torchscript` outside rdvo: OpenCV's dnn module and plain LibTorch / Python
# torch.jit.load stream the exported nets over real KITTI frames against rdvo (label model).
if(TARGET rdvo_infer)
  rdvo_add_test(export_formats_test SOURCES export_formats_test.cc TORCH LIBS rdvo_infer opencv_dnn LABELS model
                TIMEOUT 600)
endif()

# The user's own video against ground truth (tests/own_video_test.cc): trains a tiny model for 300 steps
# (~1 min), then `rdvo infer` on a 30 fps video without calibration, metric by --camera-height.
if(TARGET rdvo_eval)
  rdvo_add_test(own_video_test SOURCES own_video_test.cc TORCH LIBS rdvo_eval opencv_core opencv_imgcodecs opencv_videoio
    LABELS "eval;learning" TIMEOUT 600)
  target_include_directories(own_video_test PRIVATE ${OpenCV_INCLUDE_DIRS})
endif()

# Real single-node Slurm running both sbatch files (cluster/slurm_test.sh; exit 77 = Slurm absent). All
# its waits share one budget (about a minute is normal); the timeout adds the cleanup's 2 minutes.
rdvo_scaled_timeout(slurm_budget 600)
math(EXPR slurm_timeout "${slurm_budget} + 120")
add_test(NAME cluster_slurm COMMAND bash ${CMAKE_SOURCE_DIR}/cluster/slurm_test.sh $<TARGET_FILE:rdvo> ${slurm_budget})
set_tests_properties(cluster_slurm PROPERTIES LABELS cluster TIMEOUT ${slurm_timeout} SKIP_RETURN_CODE 77)

# Fault tests (label `fault`, tests/fault_test.cc): the rdvo binary under mpirun -np 2, killed at exact
# points by the test hooks of common/fault_hooks.h. One ctest entry per case (each < 60 s here).
if(TARGET rdvo_train_testing)
  add_executable(fault_test fault_test.cc)
  target_link_libraries(fault_test PRIVATE rdvo_train GTest::gtest rdvo_gtest_main)
  rdvo_torch_target(fault_test)
  foreach(case KillOneRank HungRankWatchdog SigtermToMpirun CtrlCWithDefaultOpenMpiSettings
          SigtermToMpirunWithAStopCheckpointTooSlowForTheGrace SigtermToOneRank
          StopCheckpointKilledInFlush CheckpointWriteInterrupted
          UnwritableOutput
          DiskFullPreprocess DiskFullCheckpoint PreprocessKilledMidShard)
    add_test(NAME fault_${case} COMMAND fault_test --gtest_filter=FaultTest.${case})
    rdvo_scaled_timeout(fault_timeout 180)
    set_tests_properties(fault_${case} PROPERTIES LABELS fault TIMEOUT ${fault_timeout} RUN_SERIAL ON SKIP_RETURN_CODE 77
      ENVIRONMENT "RDVO_BIN=${CMAKE_BINARY_DIR}/apps/rdvo;OMP_NUM_THREADS=1;OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;${RDVO_TEST_SCALE_ENV}")
  endforeach()
  # Elastic resume (tests/elastic_test.cc): 2 -> 1 and 1 -> 2 ranks, the window set and the weights
  # against an uninterrupted run; a changed global batch refused or taken with a learning-rate rule.
  add_executable(elastic_test elastic_test.cc)
  target_link_libraries(elastic_test PRIVATE rdvo_train GTest::gtest rdvo_gtest_main)
  rdvo_torch_target(elastic_test)
  foreach(case TwoRanksResumedOnOneRankKeepTheGlobalBatchByAccumulation OneRankAccumulatingResumedOnTwoRanks
          AnotherGlobalBatchIsRefusedOrTakenWithAStatedLearningRateRule)
    add_test(NAME elastic_${case} COMMAND elastic_test --gtest_filter=ElasticTest.${case})
    rdvo_scaled_timeout(elastic_timeout 300)
    set_tests_properties(elastic_${case} PROPERTIES LABELS "train;mpi;elastic" TIMEOUT ${elastic_timeout} SKIP_RETURN_CODE 77
      ENVIRONMENT "RDVO_BIN=${CMAKE_BINARY_DIR}/apps/rdvo;OMP_NUM_THREADS=1;OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;${RDVO_TEST_SCALE_ENV}")
  endforeach()
  # NaN/Inf in one rank's loss or input (RDVO_TEST_NAN_AT_STEP): in-process trainer under mpirun -np 2.
  rdvo_add_mpi_test(fault_nan_mpi_test SOURCES fault_nan_mpi_test.cc LIBS rdvo_train rdvo_train_testing TIMEOUT 180)
  set_tests_properties(fault_nan_mpi_test PROPERTIES LABELS "fault;mpi")
endif()
