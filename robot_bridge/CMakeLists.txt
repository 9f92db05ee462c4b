# robot_bridge: camera, preprocessing, App. C feedback, the 10 Hz loop, reps-robot-bridge.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc videoio)

add_library(reps_robot_bridge
  camera_source.cc
  clock.cc
  control_loop.cc
  preprocessor.cc
  robot_interface.cc
  rollout_buffer.cc
  safety_feedback.cc)
target_include_directories(reps_robot_bridge PUBLIC ${PROJECT_SOURCE_DIR} ${OpenCV_INCLUDE_DIRS})
target_link_libraries(reps_robot_bridge
  PUBLIC reps_runtime ${OpenCV_LIBS} absl::status absl::statusor absl::strings
         absl::synchronization absl::time Threads::Threads)
