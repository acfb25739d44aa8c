# bench: micro-benchmarks (Google Benchmark) and the Python reference scripts run by `rdvo bench`.
# End-to-end numbers come from `rdvo bench WHAT` (apps/cmd_bench.cc) and are recorded in BENCHMARKS.md.
if(benchmark_FOUND AND TARGET rdvo_model)
  add_executable(bench_model bench_model.cc)
  rdvo_torch_target(bench_model)
  target_link_libraries(bench_model PRIVATE rdvo_model benchmark::benchmark)
endif()

# rdvo_bench: benchmark logic behind `rdvo bench learn` and `rdvo bench preprocess` (the flags live in
# apps/cmd_bench_learn.cc and apps/cmd_bench.cc).
if(TARGET rdvo_infer AND TARGET rdvo_preprocess)
  add_library(rdvo_bench STATIC learn.cc preprocess_bench.cc)
  rdvo_torch_target(rdvo_bench)
  target_link_libraries(rdvo_bench PUBLIC rdvo_infer rdvo_eval rdvo_preprocess rdvo_model)
  target_link_libraries(rdvo PRIVATE rdvo_bench)
endif()
# rdvo_bench_scaling: `rdvo bench scaling` (issue 17): the scaling model (scaling_model.h, pure
# arithmetic) and its measurements (scaling.h; the flags live in apps/cmd_bench_scaling.cc).
if(TARGET rdvo_train AND TARGET rdvo_preprocess AND TARGET rdvo_model)
  add_library(rdvo_bench_scaling STATIC scaling_model.cc scaling.cc)
  rdvo_torch_target(rdvo_bench_scaling)
  target_link_libraries(rdvo_bench_scaling PUBLIC rdvo_train rdvo_preprocess rdvo_model rdvo_files)
  target_link_libraries(rdvo PRIVATE rdvo_bench_scaling)
  rdvo_add_test(bench_scaling_test SOURCES scaling_test.cc TORCH LIBS rdvo_bench_scaling LABELS bench TIMEOUT 60)
endif()
# rdvo_bench_train: the timed training step, FLOP count and op profile behind `rdvo bench train | gemm |
# ranks` (train_step.h; the flags and tables live in apps/cmd_bench_train.cc).
if(TARGET rdvo_train_testing AND TARGET rdvo_model)
  add_library(rdvo_bench_train STATIC train_step.cc)
  rdvo_torch_target(rdvo_bench_train)
  target_link_libraries(rdvo_bench_train PUBLIC rdvo_train rdvo_train_testing rdvo_model)
  target_link_libraries(rdvo PRIVATE rdvo_bench_train)
  rdvo_add_test(bench_train_step_test SOURCES train_step_test.cc TORCH LIBS rdvo_bench_train LABELS bench TIMEOUT 120)
endif()
if(TARGET rdvo_bench AND TARGET rdvo_train)
  # Learning against ground truth (issue 13): minutes of training, so label slow. One ctest entry per
  # case, each with the whole timeout, and OMP_WAIT_POLICY=PASSIVE: on a fully loaded machine (two suites
  # side by side) LibTorch's spinning OpenMP threads made the supervised case take 468 s (PASSIVE: 231 s,
  # the same metrics) and the three cases together did not fit 1200 s (BENCHMARKS.md "CI time").
  # RUN_SERIAL: each case trains on 2 threads, so two at once under `ctest -j` would oversubscribe.
  rdvo_add_test(bench_learn_test SOURCES learn_test.cc TORCH LIBS rdvo_bench rdvo_train
    LABELS "learning;slow" TIMEOUT 2400
    CASES LearningTest.SupervisedTinyOnHeldOutSequence LearningTest.UnsupervisedTinyOnHeldOutSequence
          LearningTest.OverfittingRealKittiRawLowersPhotometricAndLidarDepthError
    ENV OMP_WAIT_POLICY=PASSIVE SERIAL)
endif()
