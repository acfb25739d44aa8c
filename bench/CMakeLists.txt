# bench: micro-benchmarks (Google Benchmark) and the Python reference scripts run by `rdvo bench`.
# End-to-end numbers come from `rdvo bench WHAT` (apps/cmd_bench.cc) and are recorded in BENCHMARKS.md.
if(benchmark_FOUND AND TARGET rdvo_model)
  add_executable(bench_model bench_model.cc)
  rdvo_torch_target(bench_model)
  target_link_libraries(bench_model PRIVATE rdvo_model benchmark::benchmark)
endif()

# rdvo_bench: benchmark logic behind `rdvo bench learn` (the flags live in apps/cmd_bench_learn.cc).
if(TARGET rdvo_infer AND TARGET rdvo_preprocess)
  add_library(rdvo_bench STATIC learn.cc)
  rdvo_torch_target(rdvo_bench)
  target_link_libraries(rdvo_bench PUBLIC rdvo_infer rdvo_eval rdvo_preprocess rdvo_model)
  target_link_libraries(rdvo PRIVATE rdvo_bench)
endif()
if(TARGET rdvo_bench AND TARGET rdvo_train)
  # Learning against ground truth (issue 13): minutes of training, so label slow.
  rdvo_add_test(bench_learn_test SOURCES learn_test.cc TORCH LIBS rdvo_bench rdvo_train
    LABELS "learning;slow" TIMEOUT 1200)
endif()
