# NP-REPS learning service: one build for the learner, the workers and the tools.
# Each folder adds its own targets; `ctest` runs every test (see tests/).
cmake_minimum_required(VERSION 3.25)
project(np_reps VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(REPS_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(REPS_NATIVE_ARCH "Optimise for the build machine's CPU (-march=native)" ON)
option(REPS_BUILD_BENCHMARKS "Build the Google Benchmark programs in tests/perf" ON)

add_compile_options(-Wall -Wextra)
# What every binary's --version prints after its name, and GetStatus's server_version.
add_compile_definitions(REPS_VERSION="${PROJECT_VERSION}")
if(REPS_NATIVE_ARCH AND NOT REPS_SANITIZE)
  add_compile_options(-march=native)
  # GCC 12's AVX-512 intrinsics (_mm512_undefined_pd) trip -Wmaybe-uninitialized inside Eigen
  # (GCC bug 105593, fixed in GCC 13); -Wuninitialized for definite cases stays on.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    add_compile_options(-Wno-maybe-uninitialized)
  endif()
endif()
if(REPS_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(absl REQUIRED)
find_package(Threads REQUIRED)

enable_testing()
include(GoogleTest)

set(REPS_TEST_TMPDIR ${CMAKE_BINARY_DIR}/test-tmp)
file(MAKE_DIRECTORY ${REPS_TEST_TMPDIR})
# Made again by every build, so that deleting it does not fail the tests that write there.
add_custom_target(reps_test_tmpdir ALL COMMAND ${CMAKE_COMMAND} -E make_directory ${REPS_TEST_TMPDIR})

# reps_add_test(NAME SOURCES src... LIBS lib... [LABELS label] [TIMEOUT s])
# One GoogleTest binary registered as one CTest test per TEST().
function(reps_add_test name)
  cmake_parse_arguments(ARG "" "TIMEOUT" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} GTest::gmock GTest::gtest_main)
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 300)
  endif()
  if(NOT ARG_LABELS)
    set(ARG_LABELS unit)
  endif()
  # gtest_discover_tests flattens list-valued PROPERTIES, so a test gets one label (its area).
  # ::testing::TempDir() is $TEST_TMPDIR: the files tests write for a person to look at (plots,
  # CSVs) go to <build>/test-tmp, not /tmp, and are overwritten by the next run.
  list(GET ARG_LABELS 0 label)
  gtest_discover_tests(${name}
    WORKING_DIRECTORY ${CMAKE_BINARY_DIR}
    PROPERTIES TIMEOUT ${ARG_TIMEOUT} LABELS ${label}
      ENVIRONMENT TEST_TMPDIR=${REPS_TEST_TMPDIR}
    DISCOVERY_TIMEOUT 60)
endfunction()

# reps_add_benchmark(NAME SOURCES src... LIBS lib... [SMOKE_ARGS args...])
# A Google Benchmark program. CTest runs it once as a smoke test (every benchmark, one
# iteration) with a private $TMPDIR that must be empty afterwards (a benchmark that leaves its
# scratch files behind fails); real measurements are taken by running the binary itself (see
# README).
function(reps_add_benchmark name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS;SMOKE_ARGS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} benchmark::benchmark)
  add_test(NAME ${name}_smoke
    COMMAND sh -c "d=$(mktemp -d) && TMPDIR=\"$d\" \"$0\" \"$@\" && { rmdir \"$d\" || { echo \"left in TMPDIR:\"; ls -A \"$d\"; rm -rf \"$d\"; exit 1; }; }"
      $<TARGET_FILE:${name}> --benchmark_min_time=0 ${ARG_SMOKE_ARGS})
  set_tests_properties(${name}_smoke PROPERTIES LABELS "benchmark-smoke" TIMEOUT 600)
endfunction()

# Folders in dependency order: the wire contract, the policy runtime and client library, the
# learner and its daemon, the simulators and workers, the robot bridge, then the tests.
add_subdirectory(proto)
add_subdirectory(client)
add_subdirectory(server)
add_subdirectory(sim)
add_subdirectory(robot_bridge)
add_subdirectory(tests)
