# Tests of robot_bridge: App. C feedback, preprocessing, cameras, the robot registry, the
# durable buffer and the control loop (fakes.h: camera, robot, policy source on a ManualClock).
reps_add_test(reps_robot_bridge_test
  SOURCES clock_test.cc safety_feedback_test.cc preprocessor_test.cc camera_source_test.cc
    robot_interface_test.cc rollout_buffer_test.cc control_loop_test.cc
  LIBS reps_robot_bridge LABELS unit)
