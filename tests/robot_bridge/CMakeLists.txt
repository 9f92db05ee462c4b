# Tests of robot_bridge: App. C feedback, preprocessing, cameras, the control loop, the buffer.
reps_add_test(reps_robot_bridge_test
  SOURCES safety_feedback_test.cc preprocessor_test.cc camera_source_test.cc
    rollout_buffer_test.cc control_loop_test.cc
  LIBS reps_robot_bridge LABELS unit)
