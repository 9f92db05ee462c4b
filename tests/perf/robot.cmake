# Robot bridge benchmarks. The ctest smoke run shortens the real-time jitter run to 2 s; the
# README's figures come from `bench_robot` itself (BM_RealTimeJitter10Hz runs 60 s by default).
reps_add_benchmark(bench_robot
  SOURCES bench_robot.cc
  LIBS reps_robot_bridge
  SMOKE_ARGS --jitter_seconds=2)
