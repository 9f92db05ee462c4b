# Service benchmarks (tests/perf/bench_service.cc): loopback gRPC, fake learner, plus the real
# learner on the pendulum when the learner library is there. Included by tests/perf/CMakeLists.txt.
# Run the binary itself for measurements; ctest runs a smoke pass.
set(_bench_service_libs reps_service)
if(TARGET reps_service_learner AND TARGET reps_sim)
  list(APPEND _bench_service_libs reps_service_learner reps_sim)
endif()
reps_add_benchmark(bench_service
  SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/bench_service.cc
  LIBS ${_bench_service_libs})
target_include_directories(bench_service PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(bench_service PRIVATE REPS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
if(TARGET reps_service_learner AND TARGET reps_sim)
  target_compile_definitions(bench_service PRIVATE REPS_HAVE_LEARNER)
endif()
