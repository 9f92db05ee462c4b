# Tests of robot_bridge: App. C feedback, preprocessing, cameras, the robot registry, the
# durable buffer and the control loop (fakes.h: camera, robot, policy source on a ManualClock),
# the simulated robot and camera (--lockstep end to end), the offline "robot" environment and
# the App. C safety property test. One binary: ctest starts a process per test.
reps_add_test(reps_robot_bridge_test
  SOURCES clock_test.cc braking_envelope_test.cc safety_feedback_test.cc preprocessor_test.cc
    camera_source_test.cc swingup_planner_test.cc
    robot_interface_test.cc rollout_buffer_test.cc control_loop_test.cc
    simulated_robot_test.cc simulated_camera_test.cc robot_environment_test.cc
  LIBS reps_robot_bridge reps_experiment LABELS unit)

# reps-robot-bridge across processes against reps-server on free loopback ports (the store is
# read directly afterwards to compare roll-out ids).
reps_add_test(reps_robot_bridge_process_test
  SOURCES bridge_process_test.cc
  LIBS reps_service reps_proto
  LABELS service
  TIMEOUT 300)
add_dependencies(reps_robot_bridge_process_test reps-server reps-robot-bridge)
target_include_directories(reps_robot_bridge_process_test PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(reps_robot_bridge_process_test PRIVATE
  REPS_SERVER_PATH="$<TARGET_FILE:reps-server>"
  REPS_BRIDGE_PATH="$<TARGET_FILE:reps-robot-bridge>")

# The learner link (robot_bridge/learner_link.h) on the client library's fake stub.
reps_add_test(reps_robot_bridge_link_test
  SOURCES learner_link_test.cc
  LIBS reps_robot_bridge_link reps_convert LABELS unit)
target_include_directories(reps_robot_bridge_link_test PRIVATE ${PROJECT_SOURCE_DIR})

# reps-swingup-probe runs and reports (two roll-outs; the README quotes the full runs).
add_test(NAME reps_swingup_probe_smoke COMMAND reps-swingup-probe --episodes=2)
set_tests_properties(reps_swingup_probe_smoke PROPERTIES LABELS unit TIMEOUT 120
  PASS_REGULAR_EXPRESSION "reached upright in [0-9]+ of 2 roll-outs")
