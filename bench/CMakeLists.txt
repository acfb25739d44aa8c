# bench: micro-benchmarks (Google Benchmark) and the Python reference scripts run by `rdvo bench`.
# End-to-end numbers come from `rdvo bench WHAT` (apps/cmd_bench.cc) and are recorded in BENCHMARKS.md.
if(benchmark_FOUND AND TARGET rdvo_model)
  add_executable(bench_model bench_model.cc)
  rdvo_torch_target(bench_model)
  target_link_libraries(bench_model PRIVATE rdvo_model benchmark::benchmark)
endif()
