# robot_bridge: camera, preprocessing, App. C feedback, the 10 Hz loop, the simulated robot and
# camera (--robot=sim --camera=sim, --lockstep), the offline "robot" environment, reps-robot-bridge.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc videoio)

add_library(reps_robot_bridge
  camera_source.cc
  clock.cc
  control_loop.cc
  preprocessor.cc
  robot_environment.cc
  robot_interface.cc
  rollout_buffer.cc
  braking_envelope.cc
  safety_feedback.cc
  simulated_camera.cc
  simulated_robot.cc
  swingup_planner.cc)
target_include_directories(reps_robot_bridge PUBLIC ${PROJECT_SOURCE_DIR} ${OpenCV_INCLUDE_DIRS})
target_link_libraries(reps_robot_bridge
  PUBLIC reps_runtime reps_sim ${OpenCV_LIBS} absl::status absl::statusor absl::strings
         absl::synchronization absl::time Threads::Threads)

# The bridge's link to the learner through the service client library (gRPC), and the --show
# live view and phase plot (client/plot). Separate so reps_robot_bridge builds without gRPC.
add_library(reps_robot_bridge_link
  learner_link.cc
  live_view.cc)
target_link_libraries(reps_robot_bridge_link
  PUBLIC reps_robot_bridge reps_client reps_plot absl::str_format)

add_executable(reps-robot-bridge reps_robot_bridge_main.cc)
target_link_libraries(reps-robot-bridge PRIVATE reps_robot_bridge_link reps_cli_flags
  absl::flags absl::flags_parse absl::flags_usage)

# Imitation of a joint-state controller by the learner's policy fit (imitation.h): a diagnostic
# of the policy class from vision. Its own target: it links the learner, the bridge does not.
add_library(reps_imitation imitation.cc)
target_link_libraries(reps_imitation PUBLIC reps_robot_bridge reps_experiment)

# A diagnostic: a hand-written swing-up controller under the bridge's constraints (README).
add_executable(reps-swingup-probe swingup_probe_main.cc)
target_link_libraries(reps-swingup-probe PRIVATE reps_imitation
  absl::flags absl::flags_parse absl::flags_usage)
