# Service benchmarks (tests/perf/bench_service.cc): loopback gRPC, fake learner. Included by
# tests/perf/CMakeLists.txt. Run the binary itself for measurements; ctest runs a smoke pass.
reps_add_benchmark(bench_service
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/bench_service.cc
  LIBS reps_service)
target_include_directories(bench_service PRIVATE ${PROJECT_SOURCE_DIR})
