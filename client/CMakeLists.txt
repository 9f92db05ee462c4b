# client/runtime: the policy runtime a worker runs (no gRPC): generator, feature map, policies.
add_library(reps_runtime
  runtime/det_math.cc
  runtime/rng.cc
  runtime/feature_map.cc
  runtime/policy.cc
  runtime/gaussian_policy.cc
  runtime/held_draw_policy.cc
  runtime/policy_divergence.cc
  runtime/rollout.cc)
target_include_directories(reps_runtime PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(reps_runtime PUBLIC Eigen3::Eigen absl::status absl::statusor absl::strings)
# The generator and the feature evaluation are specified bit for bit: no fused multiply-add.
# -fno-trapping-math only lets GCC vectorise floor() in the cosine loop; values stay IEEE.
set_source_files_properties(runtime/rng.cc runtime/feature_map.cc
  PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
set_source_files_properties(runtime/det_math.cc
  PROPERTIES COMPILE_OPTIONS "-ffp-contract=off;-fno-trapping-math")

# client/plot: line plots, heat maps and colour-coded scatter plots written to PNG with OpenCV
# (no gRPC), for reps-experiment and reps-cli.
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
add_library(reps_plot
  plot/canvas.cc
  plot/axes.cc
  plot/colormap.cc
  plot/line_plot.cc
  plot/heat_map.cc
  plot/scatter_plot.cc
  plot/phase_plot.cc)
target_include_directories(reps_plot PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(reps_plot SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_link_libraries(reps_plot PUBLIC Eigen3::Eigen absl::status absl::statusor absl::strings
  opencv_core opencv_imgproc opencv_imgcodecs)

# client/rpc: the gRPC client side (conversions, learner client).
add_subdirectory(rpc)
# client/cli: reps-cli and the connection flags shared with reps-sim.
add_subdirectory(cli)
