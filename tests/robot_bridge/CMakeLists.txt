# Tests of robot_bridge: App. C feedback, preprocessing, cameras, the robot registry, the
# durable buffer and the control loop (fakes.h: camera, robot, policy source on a ManualClock),
# the simulated robot and camera (--lockstep end to end), the offline "robot" environment and
# the App. C safety property test. One binary: ctest starts a process per test.
reps_add_test(reps_robot_bridge_test
  SOURCES clock_test.cc braking_envelope_test.cc safety_feedback_test.cc preprocessor_test.cc
    camera_source_test.cc swingup_planner_test.cc
    robot_interface_test.cc rollout_buffer_test.cc control_loop_test.cc
    simulated_robot_test.cc simulated_camera_test.cc robot_environment_test.cc imitation_test.cc
  LIBS reps_robot_bridge reps_imitation reps_experiment LABELS unit)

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
  SOURCES learner_link_test.cc live_view_test.cc
  LIBS reps_robot_bridge_link reps_convert LABELS unit)
target_include_directories(reps_robot_bridge_link_test PRIVATE ${PROJECT_SOURCE_DIR})

# reps-swingup-probe runs and reports (two roll-outs; the README quotes the full runs).
add_test(NAME reps_swingup_probe_smoke COMMAND reps-swingup-probe --episodes=2)
set_tests_properties(reps_swingup_probe_smoke PROPERTIES LABELS unit TIMEOUT 120
  PASS_REGULAR_EXPRESSION "reached upright in [0-9]+ of 2 roll-outs")
# --start_angles: the planner runs from exactly the listed angles; a bad entry is refused by name.
add_test(NAME reps_swingup_probe_start_angles
  COMMAND reps-swingup-probe --controller=cem --cem_iterations=1 --safety=sim-envelope
    --start_angles=-1,-2.5)
set_tests_properties(reps_swingup_probe_start_angles PROPERTIES LABELS unit TIMEOUT 120
  PASS_REGULAR_EXPRESSION "start -1.000: .*start -2.500: .*of 2 start angles")
# --cem_timings / --cem_validation: the plan is scored on two timings and replayed on three
# fresh ones, and the summary counts the replays; a negative validation count is refused.
add_test(NAME reps_swingup_probe_cem_timings
  COMMAND reps-swingup-probe --controller=cem --cem_iterations=1 --safety=sim-envelope
    --start_angles=-1 --cem_timings=2 --cem_validation=3)
set_tests_properties(reps_swingup_probe_cem_timings PROPERTIES LABELS unit TIMEOUT 120
  PASS_REGULAR_EXPRESSION
  "scored on 2 frame timing.*of its 2 search timing.*on 3 fresh frame timings it ends upright in [0-3].*fresh frame timings: [0-3] of 3 end upright")
# --controller=cem-feedback: one round of the feedback search, validated on two fresh timings;
# bandwidths that are not three positive numbers are refused.
add_test(NAME reps_swingup_probe_cem_feedback
  COMMAND reps-swingup-probe --controller=cem-feedback --cem_iterations=1 --safety=sim-envelope
    --feedback_features=10 --cem_validation=2)
set_tests_properties(reps_swingup_probe_cem_feedback PROPERTIES LABELS unit TIMEOUT 120
  PASS_REGULAR_EXPRESSION
  "over the 10 weights.*ends upright in [0-9]+ of its 10 search roll-outs.*on 2 fresh frame timings per start angle: [0-9]+ of 20 roll-outs end upright")
add_test(NAME reps_swingup_probe_bad_feedback_bandwidths
  COMMAND reps-swingup-probe --controller=cem-feedback --feedback_bandwidths=1,-2,1)
set_tests_properties(reps_swingup_probe_bad_feedback_bandwidths PROPERTIES LABELS unit
  TIMEOUT 60 PASS_REGULAR_EXPRESSION "--feedback_bandwidths '1,-2,1': '-2' is not a finite number > 0")
# --frame_jitter_ms reaches the simulated camera: with no jitter every timing is the same, so the
# plan found from the first start angle (seed 5) ends upright on all three fresh timings too
# (with the default 3 ms it carries to 4 of 20); a jitter of more than half the frame period
# is refused by the camera's own check.
add_test(NAME reps_swingup_probe_no_jitter
  COMMAND reps-swingup-probe --controller=cem --safety=sim-envelope --start_angles=-3.5916
    --frame_jitter_ms=0 --cem_validation=3)
set_tests_properties(reps_swingup_probe_no_jitter PROPERTIES LABELS unit TIMEOUT 120
  PASS_REGULAR_EXPRESSION
  "ends upright in 1 of its 1 search timing\\(s\\); on 3 fresh frame timings it ends upright in 3")
add_test(NAME reps_swingup_probe_bad_jitter
  COMMAND reps-swingup-probe --controller=cem --frame_jitter_ms=20)
set_tests_properties(reps_swingup_probe_bad_jitter PROPERTIES LABELS unit TIMEOUT 60
  PASS_REGULAR_EXPRESSION "SimulatedCameraOptions.jitter is 20ms")
add_test(NAME reps_swingup_probe_bad_validation
  COMMAND reps-swingup-probe --controller=cem --cem_validation=-1)
set_tests_properties(reps_swingup_probe_bad_validation PROPERTIES LABELS unit TIMEOUT 60
  PASS_REGULAR_EXPRESSION "--cem_validation is -1, need >= 0")
# --drive_inertia reaches the simulated robot (the set-up line adds the rod's 0.213 kg m^2) and
# is checked by the robot's own option check.
add_test(NAME reps_swingup_probe_drive_inertia
  COMMAND reps-swingup-probe --episodes=1 --drive_inertia=0.1 --torque_limit=2.7)
set_tests_properties(reps_swingup_probe_drive_inertia PROPERTIES LABELS unit TIMEOUT 60
  PASS_REGULAR_EXPRESSION
  "simulated robot: motor 2.7 N m, inertia 0.313 kg m\\^2 \\(rod 0.213 \\+ drive 0.1\\)")
add_test(NAME reps_swingup_probe_bad_drive_inertia
  COMMAND reps-swingup-probe --drive_inertia=-1)
set_tests_properties(reps_swingup_probe_bad_drive_inertia PROPERTIES LABELS unit TIMEOUT 60
  PASS_REGULAR_EXPRESSION "robot pendulum drive_inertia must be finite and >= 0, got -1")
add_test(NAME reps_swingup_probe_bad_start_angle
  COMMAND reps-swingup-probe --start_angles=-1,x)
set_tests_properties(reps_swingup_probe_bad_start_angle PROPERTIES LABELS unit TIMEOUT 60
  PASS_REGULAR_EXPRESSION "--start_angles: start angle 'x' \\(in '-1,x'\\) is not a number")

# deploy/run-robot.sh (issue 5's protocol through the service) end to end on one short run:
# server, bridge learning for one update, the 20-roll-out evaluation, curve and phase plot;
# and its refusal of a bad option. The full protocol's numbers are in robot_bridge/README.md.
add_test(NAME reps_run_robot_script_smoke
  COMMAND bash ${PROJECT_SOURCE_DIR}/deploy/run-robot.sh --skip-build --build ${PROJECT_BINARY_DIR}
    --only joints --seeds 7 --iterations 1 --results ${CMAKE_CURRENT_BINARY_DIR}/run-robot-smoke)
set_tests_properties(reps_run_robot_script_smoke PROPERTIES LABELS service TIMEOUT 240
  PASS_REGULAR_EXPRESSION "joints-seed7 +learn exit 0, eval exit 0, .*[0-9]+ of 20 roll-outs end within 0.30 rad")
# A TERM sent to run-robot.sh alone stops its learning bridge and server at once (exit 130).
add_test(NAME reps_run_robot_script_stops_on_term
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/run_robot_script_term_test.sh ${PROJECT_SOURCE_DIR}
    ${PROJECT_BINARY_DIR} ${CMAKE_CURRENT_BINARY_DIR}/run-robot-term)
set_tests_properties(reps_run_robot_script_stops_on_term PROPERTIES LABELS service TIMEOUT 120)
add_test(NAME reps_run_robot_script_bad_option
  COMMAND bash ${PROJECT_SOURCE_DIR}/deploy/run-robot.sh --skip-build --only arm)
set_tests_properties(reps_run_robot_script_bad_option PROPERTIES LABELS unit TIMEOUT 30
  PASS_REGULAR_EXPRESSION "--only: unknown observation 'arm'; valid: vision, joints")
# A seed listed twice is refused (before, --seeds 1,2,3,3 counted as the full protocol, writing
# results/robot/service, and ran seed 3 twice into the same files).
add_test(NAME reps_run_robot_script_refuses_a_repeated_seed
  COMMAND sh -c "bash '${PROJECT_SOURCE_DIR}/deploy/run-robot.sh' --skip-build --seeds 1,2,3,3 2>&1; echo \"exit=$?\"")
set_tests_properties(reps_run_robot_script_refuses_a_repeated_seed PROPERTIES LABELS unit
  TIMEOUT 30 PASS_REGULAR_EXPRESSION "--seeds: '3' is listed twice in '1,2,3,3'\nexit=2")
# --controller=imitate: a teacher, the learner's policy fitted to it over two rounds (the second
# a DAgger round), each scored beside the teacher, exit 0; bad settings are refused by name with
# exit 2.
add_test(NAME reps_swingup_probe_imitate
  COMMAND sh -c "\"$<TARGET_FILE:reps-swingup-probe>\" --controller=imitate --safety=servo --observation=joints --feedback_features=20 --cem_iterations=2 --cem_validation=0 --imitation_rollouts=4 --imitation_rounds=2 --features=100 --eval_rollouts=3; echo \"exit=$?\"")
set_tests_properties(reps_swingup_probe_imitate PROPERTIES LABELS unit TIMEOUT 120
  PASS_REGULAR_EXPRESSION "teacher on the 3 evaluation roll-outs.*round 1: 4 roll-outs.*round 2: 8 roll-outs \\(\\+ the student's\\).*mean policy ends upright in [0-9]+ %.*exit=0([^0-9]|$)")
add_test(NAME reps_swingup_probe_imitate_bad_observation
  COMMAND sh -c "\"$<TARGET_FILE:reps-swingup-probe>\" --controller=imitate --observation=pixels --cem_iterations=1 2>&1; echo \"exit=$?\"")
set_tests_properties(reps_swingup_probe_imitate_bad_observation PROPERTIES LABELS unit
  TIMEOUT 60 PASS_REGULAR_EXPRESSION "--observation: robot observation mode 'pixels' is unknown.*exit=2([^0-9]|$)")
add_test(NAME reps_swingup_probe_imitate_bad_rollouts
  COMMAND sh -c "\"$<TARGET_FILE:reps-swingup-probe>\" --controller=imitate --imitation_rollouts=1 2>&1; echo \"exit=$?\"")
set_tests_properties(reps_swingup_probe_imitate_bad_rollouts PROPERTIES LABELS unit
  TIMEOUT 60 PASS_REGULAR_EXPRESSION "--imitation_rollouts is 1 \\(need >= 2\\).*exit=2([^0-9]|$)")
# --policy_method: the student a sparse GP policy (Sec. 2.7's PLV); subsample, unknown names and
# options the learner refuses (rff-exact-dual with vision's PCA) refused before the teacher's
# search.
add_test(NAME reps_swingup_probe_imitate_sparse_student
  COMMAND sh -c "\"$<TARGET_FILE:reps-swingup-probe>\" --controller=imitate --safety=servo --observation=joints --feedback_features=20 --cem_iterations=2 --cem_validation=0 --imitation_rollouts=4 --imitation_rounds=1 --features=30 --eval_rollouts=2 --policy_method=plv; echo \"exit=$?\"")
set_tests_properties(reps_swingup_probe_imitate_sparse_student PROPERTIES LABELS unit TIMEOUT 120
  PASS_REGULAR_EXPRESSION "student: the learner's policy \\(plv\\) from joints.*round 1: 4 roll-outs.*mean policy ends upright in [0-9]+ %.*exit=0([^0-9]|$)")
add_test(NAME reps_swingup_probe_bad_policy_method
  COMMAND sh -c "\"$<TARGET_FILE:reps-swingup-probe>\" --controller=joint-dual --policy_method=subsample 2>&1; \"$<TARGET_FILE:reps-swingup-probe>\" --controller=imitate --policy_method=kernel 2>&1; \"$<TARGET_FILE:reps-swingup-probe>\" --controller=imitate --observation=vision --policy_method=rff-exact-dual 2>&1; echo \"exit=$?\"")
set_tests_properties(reps_swingup_probe_bad_policy_method PROPERTIES LABELS unit
  TIMEOUT 60 PASS_REGULAR_EXPRESSION "--policy_method=subsample fits a subset.*--policy_method: method 'kernel' is not valid.*--policy_method=rff-exact-dual on vision: method = rff-exact-dual needs pca off.*exit=2([^0-9]|$)")
# --controller=joint-dual: one update with the dual on the joint state and the policy on the
# observation (vision: the 601 numbers), scored, exit 0; a bad iteration count is refused.
add_test(NAME reps_swingup_probe_joint_dual
  COMMAND sh -c "\"$<TARGET_FILE:reps-swingup-probe>\" --controller=joint-dual --safety=servo --observation=vision --features=40 --iterations=1 --eval_rollouts=2; echo \"exit=$?\"")
set_tests_properties(reps_swingup_probe_joint_dual PROPERTIES LABELS unit TIMEOUT 120
  PASS_REGULAR_EXPRESSION "policy \\(rff\\) on vision \\(601 dims\\).*iteration 1: window reward per step .*mean policy ends upright in [0-9]+ %.*exit=0([^0-9]|$)")
add_test(NAME reps_swingup_probe_joint_dual_bad_iterations
  COMMAND sh -c "\"$<TARGET_FILE:reps-swingup-probe>\" --controller=joint-dual --iterations=-1 2>&1; echo \"exit=$?\"")
set_tests_properties(reps_swingup_probe_joint_dual_bad_iterations PROPERTIES LABELS unit
  TIMEOUT 60 PASS_REGULAR_EXPRESSION "iterations -1 \\(need >= 0\\).*exit=2([^0-9]|$)")
# A control period outside 80-125 ms (here a 60 fps camera, every third frame: 50 ms) is warned
# about at start, with the --frames_per_step that gives about 10 Hz, and the start line gives the
# period (before, a 120 fps video ran the loop at 40 Hz without a word). No learner is needed:
# the bridge holds for want of a policy until --max_seconds.
add_test(NAME reps_robot_bridge_warns_of_a_control_period_far_from_100_ms
  COMMAND sh -c "\"$<TARGET_FILE:reps-robot-bridge>\" --server=127.0.0.1:1 --experiment=robot-joints --observation=joints --robot=sim --camera=sim --lockstep --safety=servo --camera_fps=60 --max_seconds=1 --buffer_dir=\"${REPS_TEST_TMPDIR}/bridge-rate-warning\" 2>&1; echo \"exit=$?\"")
set_tests_properties(reps_robot_bridge_warns_of_a_control_period_far_from_100_ms PROPERTIES
  LABELS unit TIMEOUT 60 PASS_REGULAR_EXPRESSION
  "warning: a control step every 50.0 ms \\(20 Hz\\), not the paper's 100 ms: the camera gives 60 fps and --frames_per_step=3; --frames_per_step=6 gives about 10 Hz.*control every 3 frames \\(50.0 ms\\).*exit=0([^0-9]|$)")
# Bad values of the probe's own flags are refused naming each (before, --radius=nan was accepted,
# --frame_jitter_ms=nan was "jitter is inf", --steps=0 got a message about --episodes).
add_test(NAME reps_swingup_probe_names_its_bad_flags
  COMMAND sh -c "\"$<TARGET_FILE:reps-swingup-probe>\" --radius=nan 2>&1; echo \"exit=$?\"; \"$<TARGET_FILE:reps-swingup-probe>\" --frame_jitter_ms=nan 2>&1; echo \"exit=$?\"; \"$<TARGET_FILE:reps-swingup-probe>\" --steps=0 2>&1; echo \"exit=$?\"")
set_tests_properties(reps_swingup_probe_names_its_bad_flags PROPERTIES LABELS unit TIMEOUT 60
  PASS_REGULAR_EXPRESSION "--radius is nan; need \\(0, pi\\] rad\nexit=2\n.*--frame_jitter_ms is nan; need finite >= 0\nexit=2\n.*--steps is 0; need >= 1\nexit=2")
