// reps-swingup-probe: can the simulated robot be swung up within one roll-out at all, under the
// bridge's constraints (10 Hz, torque increments |u| <= --max_increment, the App. C feedback
// preset, the 2.5 N m motor)? Runs a hand-written energy-pumping controller with a speed guard
// and a PD balance near upright on the offline "robot" environment (joint observations) and
// reports how many roll-outs reach |theta| < --radius and how many end there (the issue's
// evaluation: the last --last_steps steps upright), and the drive faults. A diagnostic for the
// learning runs (robot_bridge/README.md), not a benchmark: a heuristic that fails does not
// prove a task impossible, but one that succeeds shows a policy exists. --controller=cem and
// cem-feedback search open-loop plans and state feedbacks instead (swingup_planner.h);
// --controller=imitate fits the learner's own policy to the searched feedback from vision or
// joints (imitation.h), to tell what the policy class can represent from what learning finds.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "absl/flags/flag.h"
#include "absl/flags/usage.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "client/runtime/status_macros.h"
#include "client/cli/help_flags.h"
#include "robot_bridge/imitation.h"
#include "server/learner/learner.h"
#include "robot_bridge/robot_environment.h"
#include "robot_bridge/safety_feedback.h"
#include "robot_bridge/swingup_planner.h"
#include "sim/experiment.h"
#include "sim/robot_pendulum.h"

ABSL_FLAG(std::string, safety, "sim-tuned",
          "App. C feedback preset: paper | sim-tuned | sim-envelope | servo (the envelope is built "
          "for --torque_limit; servo runs App. C in the simulated drive's 1 ms loop with "
          "--torque_limit as the commanded torque's limit).");
ABSL_FLAG(double, max_velocity, 0.0,
          "Override the preset's max_velocity (rad/s) in tau_max (0: keep the preset's).");
ABSL_FLAG(double, min_velocity, 0.0,
          "Override the preset's min_velocity (rad/s, negative) in tau_min (0: keep).");
ABSL_FLAG(double, torque_limit, 2.5, "The simulated motor's saturation (N m).");
ABSL_FLAG(double, drive_inertia, reps::RobotPendulumOptions{}.drive_inertia,
          "The simulated joint's reflected drive inertia (kg m^2, >= 0; the rod adds m L^2 / 3 = "
          "0.213). The sim-envelope feedback is built for it.");
ABSL_FLAG(double, frame_jitter_ms, 3.0,
          "Bound of each simulated camera frame's arrival jitter (ms; a control step spans three "
          "frames, so step durations vary by up to twice this): the transition noise.");
ABSL_FLAG(double, max_increment, 1.0, "Torque increment bound per control step (N m).");
ABSL_FLAG(int, episodes, 20, "Roll-outs to run (start angles drawn as in learning).");
ABSL_FLAG(int, steps, 50, "Control steps per roll-out.");
ABSL_FLAG(uint64_t, seed, 5, "Seed of the start angles and frame timing.");
ABSL_FLAG(double, radius, 0.3, "|theta| below this counts as upright (rad).");
ABSL_FLAG(int, last_steps, 10, "A roll-out 'ends upright' if its last this many steps are.");
ABSL_FLAG(bool, verbose, false, "Print every step of the first roll-out.");
ABSL_FLAG(std::string, controller, "heuristic",
          "heuristic: the energy-pumping + PD controller on --episodes roll-outs; cem: for each "
          "of the ten learning start angles, a cross-entropy search over open-loop increment "
          "sequences (robot_bridge/swingup_planner.h) for a fault-free plan that ends upright; "
          "cem-feedback: one cross-entropy search over the weights of a state feedback of the "
          "learner's form, u = clip(z(s)^T w) on random Fourier features of (theta, theta_dot, "
          "previous torque), scored on every start angle at once (--cem_timings per start); "
          "imitate: the cem-feedback search's best feedback as a teacher, and the learner's "
          "policy (its Sec. 2.6 policy search and Eq. 15 with --features features, weights "
          "uniform) fitted to its increments from --observation (robot_bridge/imitation.h), "
          "then scored with its mean action on --eval_rollouts roll-outs beside the teacher; "
          "joint-dual: learning (30 initial white-noise roll-outs of sd 1 N m, 10 per "
          "iteration, window 30) with the dual on the joint state and the policy on "
          "--observation fitted with the dual's weights (imitation.h), its mean scored after "
          "every update.");
ABSL_FLAG(int, feedback_features, 100, "--controller=cem-feedback: random Fourier features L.");
ABSL_FLAG(std::string, feedback_bandwidths, "0.5,1.5,1",
          "--controller=cem-feedback: the features' bandwidths on theta (rad), theta_dot "
          "(rad/s) and the previous torque (N m).");
ABSL_FLAG(std::string, start_angles, "",
          "Comma-separated start angles in radians (each inside the joint's safe range), e.g. "
          "-1.2,-1,-0.8. Empty: the ten learning start angles, -pi + {-0.45, ..., 0.45}.");
ABSL_FLAG(int, cem_iterations, 30,
          "--controller=cem and cem-feedback: search rounds (150 plans, or 100 weight vectors, "
          "each).");
ABSL_FLAG(int, cem_timings, 1,
          "--controller=cem and cem-feedback: frame timings (the robot's transition noise) per "
          "start angle each plan or feedback is scored on, the objective averaged over them (cem "
          "1 to 100, cem-feedback 1 to 1000). 1: one fixed timing per start angle.");
ABSL_FLAG(int, cem_validation, 20,
          "--controller=cem and cem-feedback: fresh frame timings per start angle the best plan "
          "(open-loop) or feedback is run on, to count how often it still ends upright (0: "
          "none).");

ABSL_FLAG(std::string, observation, "vision",
          "--controller=imitate and joint-dual: what the fitted policy sees, vision (the 601 "
          "numbers of Fig. 7) or joints (theta, theta_dot, previous torque). The teacher, and "
          "joint-dual's dual, read the joint state.");
ABSL_FLAG(double, intensity_scale, reps::PreprocessorOptions{}.intensity_scale,
          "--controller=imitate and joint-dual with --observation=vision: the feature images' "
          "units per 8-bit intensity level (reps-robot-bridge --intensity_scale).");
ABSL_FLAG(int, imitation_rollouts, 30,
          "--controller=imitate: labelled roll-outs per round (30: the learner's window).");
ABSL_FLAG(double, imitation_noise, 0.2,
          "--controller=imitate: sd (N m) of the Gaussian noise on the executed increments while "
          "collecting, so that the data covers the teacher's neighbourhood; the labels are the "
          "teacher's clean increments.");
ABSL_FLAG(int, imitation_rounds, 1,
          "--controller=imitate: rounds of collection and fit. Round 1 runs the noisy teacher; "
          "each later round runs the last fitted policy's mean plus the noise, labels its states "
          "with the teacher and refits on all data so far (DAgger).");
ABSL_FLAG(int, features, 1000,
          "--controller=imitate and joint-dual: random Fourier features of every map of the "
          "learners (the robot-vision config's 1000).");
ABSL_FLAG(std::string, policy_method, "rff",
          "--controller=imitate and joint-dual: the method (reps-experiment's --method) of the "
          "learner whose policy is fitted on --observation. The policy class differs for rff "
          "(random features, what workers run; nystrom-dual, rff-exact-dual and rbf-grid fit the "
          "same kind), exact (a GP over every window state, slow) and spgp, plv, sparse-gp "
          "(Sec. 2.7's sparse GP policies at --features window states); subsample is refused "
          "(it fits a subset), and options the learner refuses (rff-exact-dual or rbf-grid on "
          "vision) are refused before the teacher's search. The joint-dual's own dual stays "
          "rff.");
ABSL_FLAG(int, eval_rollouts, 20,
          "--controller=imitate and joint-dual: evaluation roll-outs of the fitted policy's mean "
          "(and of the teacher), the same ones for each.");
ABSL_FLAG(uint64_t, eval_seed, 1000,
          "--controller=imitate and joint-dual: the evaluation roll-outs' seed.");
ABSL_FLAG(double, epsilon, 0.8, "--controller=joint-dual: the KL bound (the robot configs' 0.8).");
ABSL_FLAG(int, iterations, 15, "--controller=joint-dual: updates after the 30 initial roll-outs.");

namespace reps {
namespace {

// The cem-feedback search's options from the flags; InvalidArgument for a bad bandwidth list.
absl::StatusOr<FeedbackPlannerOptions> FeedbackOptionsFromFlags(int last_steps) {
  FeedbackPlannerOptions fo;
  fo.iterations = absl::GetFlag(FLAGS_cem_iterations);
  fo.timing_draws = absl::GetFlag(FLAGS_cem_timings);
  fo.radius = absl::GetFlag(FLAGS_radius);
  fo.last_steps = last_steps;
  fo.num_features = absl::GetFlag(FLAGS_feedback_features);
  ASSIGN_OR_RETURN(fo.bandwidths,
                   ParseNumberList("--feedback_bandwidths",
                                   absl::GetFlag(FLAGS_feedback_bandwidths),
                                   /*allow_zero=*/false));
  if (fo.bandwidths.size() != 3) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--feedback_bandwidths is '", absl::GetFlag(FLAGS_feedback_bandwidths),
        "': need three values (theta, theta_dot, previous torque)"));
  }
  fo.seed = absl::GetFlag(FLAGS_seed);
  return fo;
}

// Prints a failed status; the exit code: 2 for bad input, 1 otherwise.
int Fail(const absl::Status& s) {
  std::fprintf(stderr, "reps-swingup-probe: %s\n", s.ToString().c_str());
  return s.code() == absl::StatusCode::kInvalidArgument ? 2 : 1;
}

// --controller=imitate and joint-dual: the robot `o` observing --observation, with
// --intensity_scale for vision.
absl::StatusOr<std::unique_ptr<RobotEnvironment>> ObservationEnvironment(
    RobotEnvironmentOptions o) {
  absl::StatusOr<ObservationKind> kind = ParseObservationKind(absl::GetFlag(FLAGS_observation));
  if (!kind.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--observation: ", kind.status().message()));
  }
  o.observation = *kind;
  o.preprocessor.intensity_scale = absl::GetFlag(FLAGS_intensity_scale);
  return RobotEnvironment::Create(o);
}

// --policy_method, parsed; InvalidArgument for an unknown name or subsample.
absl::StatusOr<LearnerMethod> PolicyMethodFromFlag() {
  absl::StatusOr<LearnerMethod> m = ParseLearnerMethod(absl::GetFlag(FLAGS_policy_method));
  if (!m.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("--policy_method: ", m.status().message()));
  }
  if (*m == LearnerMethod::kSubsample) {
    return absl::InvalidArgumentError(
        "--policy_method=subsample fits a subset of the window, not per-transition weights");
  }
  return *m;
}

// --controller=imitate and joint-dual: the learner's options for `env` with --features on
// every map and `method`, and the evaluation (--eval_rollouts from --eval_seed).
LearnerOptions StudentLearnerOptions(const Environment& env,
                                     LearnerMethod method = LearnerMethod::kFeatures) {
  LearnerOptions lo = DefaultLearnerOptions(env);
  lo.method = method;
  const int features = absl::GetFlag(FLAGS_features);
  lo.num_features_value = lo.num_features_embedding = lo.num_features_policy = features;
  return lo;
}
// "1.5469,1.93309,1.35155": searched values on a probe line.
std::string JoinNumbers(const std::vector<double>& values) {
  std::vector<std::string> out;
  for (double x : values) out.push_back(absl::StrCat(absl::SixDigits(x)));
  return absl::StrJoin(out, ",");
}

ExperimentOptions EvaluationFromFlags() {
  ExperimentOptions eval;
  eval.env = "robot";
  eval.eval_rollouts = absl::GetFlag(FLAGS_eval_rollouts);
  eval.eval_seed = absl::GetFlag(FLAGS_eval_seed);
  return eval;
}

// --controller=cem-feedback: one state feedback for all start angles, validated on fresh
// frame timings.
int RunFeedbackSearch(const RobotEnvironmentOptions& o, const std::string& preset,
                      int last_steps, int validation) {
  absl::StatusOr<FeedbackPlannerOptions> fo_or = FeedbackOptionsFromFlags(last_steps);
  if (!fo_or.ok()) {
    std::fprintf(stderr, "reps-swingup-probe: %s\n", std::string(fo_or.status().message()).c_str());
    return 2;
  }
  const FeedbackPlannerOptions& fo = *fo_or;
  const uint64_t seed = fo.seed;
  std::printf("feedback %s: cross-entropy search over the %d weights of u = clip(z(s)^T w), "
              "bandwidths %s, %d rounds x %d candidates, each run from %zu start angles x %d "
              "frame timing(s)\n", preset.c_str(), fo.num_features,
              absl::GetFlag(FLAGS_feedback_bandwidths).c_str(), fo.iterations, fo.population,
              o.start_angles.size(), fo.timing_draws);
  absl::StatusOr<FeedbackPlan> plan = PlanFeedbackSwingUp(o, seed, fo);
  if (!plan.ok()) {
    std::fprintf(stderr, "reps-swingup-probe: %s\n", plan.status().ToString().c_str());
    return plan.status().code() == absl::StatusCode::kInvalidArgument ? 2 : 1;
  }
  std::printf("best feedback: ends upright in %d of its %d search roll-outs, %d drive faults, "
              "objective %.2f\n", plan->upright, plan->rollouts, plan->faulted, plan->score);
  if (validation > 0) {
    std::vector<uint64_t> fresh;
    for (int j = 0; j < validation; ++j) fresh.push_back(seed + 2000000 + j);
    absl::StatusOr<int> up = CountUprightFeedback(o, *plan, fresh, fo);
    if (!up.ok()) {
      std::fprintf(stderr, "reps-swingup-probe: %s\n", up.status().ToString().c_str());
      return 1;
    }
    std::printf("on %d fresh frame timings per start angle: %d of %zu roll-outs end upright\n",
                validation, *up, validation * o.start_angles.size());
  }
  return 0;
}

// --controller=imitate: the cem-feedback teacher, then the learner's policy fitted to it from
// --observation (robot_bridge/imitation.h), round by round, each scored beside the teacher.
int RunImitation(RobotEnvironmentOptions o, const std::string& preset, int last_steps,
                 int validation) {
  const int rollouts = absl::GetFlag(FLAGS_imitation_rollouts);
  const int rounds = absl::GetFlag(FLAGS_imitation_rounds);
  const double noise = absl::GetFlag(FLAGS_imitation_noise);
  const int features = absl::GetFlag(FLAGS_features);
  if (rollouts < 2 || rounds < 1 || !(noise >= 0.0) || !std::isfinite(noise) ||
      features < 1 ||
      absl::GetFlag(FLAGS_eval_rollouts) < 1) {
    return Fail(absl::InvalidArgumentError(absl::StrCat(
        "--imitation_rollouts is ", rollouts, " (need >= 2), --imitation_rounds ", rounds,
        " (need >= 1), --imitation_noise ", noise, " (need finite >= 0), --features ", features,
        " (need >= 1), --eval_rollouts ",
        absl::GetFlag(FLAGS_eval_rollouts), " (need >= 1)")));
  }
  absl::StatusOr<LearnerMethod> method = PolicyMethodFromFlag();
  if (!method.ok()) return Fail(method.status());
  // The student's environment (checked before the teacher's search).
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env = ObservationEnvironment(o);
  if (!env.ok()) return Fail(env.status());
  // The student's options, checked before the teacher's search (e.g. rff-exact-dual refuses
  // vision's PCA).
  const LearnerOptions lo = StudentLearnerOptions(**env, *method);
  if (absl::Status s = lo.Validate(); !s.ok()) {
    return Fail(absl::InvalidArgumentError(absl::StrCat(
        "--policy_method=", LearnerMethodName(*method), " on ", absl::GetFlag(FLAGS_observation),
        ": ", s.message())));
  }
  absl::StatusOr<FeedbackPlannerOptions> fo = FeedbackOptionsFromFlags(last_steps);
  if (!fo.ok()) return Fail(fo.status());

  // The teacher: the state feedback the cross-entropy search finds (joint observations).
  std::printf("teacher: cem-feedback %s, %d rounds x %d candidates, %d features, bandwidths "
              "%s, %zu start angles x %d frame timing(s)\n", preset.c_str(), fo->iterations,
              fo->population, fo->num_features,
              absl::GetFlag(FLAGS_feedback_bandwidths).c_str(), o.start_angles.size(),
              fo->timing_draws);
  std::fflush(stdout);
  absl::StatusOr<FeedbackPlan> plan = PlanFeedbackSwingUp(o, fo->seed, *fo);
  if (!plan.ok()) return Fail(plan.status());
  std::printf("teacher: ends upright in %d of its %d search roll-outs, %d drive faults\n",
              plan->upright, plan->rollouts, plan->faulted);
  if (validation > 0) {
    std::vector<uint64_t> fresh;
    for (int j = 0; j < validation; ++j) fresh.push_back(fo->seed + 2000000 + j);
    absl::StatusOr<int> up = CountUprightFeedback(o, *plan, fresh, *fo);
    if (!up.ok()) return Fail(up.status());
    std::printf("teacher: on %d fresh frame timings per start angle %d of %zu end upright\n",
                validation, *up, validation * o.start_angles.size());
  }
  const double bound = o.max_increment;
  const JointController teacher = [&plan, bound](const Eigen::VectorXd& s) {
    return FeedbackIncrement(*plan, s, bound);
  };

  const ExperimentOptions eval = EvaluationFromFlags();
  const PrivilegedPolicy clean_teacher(env->get(), teacher, 0.0);
  absl::StatusOr<Evaluation> te = EvaluatePolicy(**env, clean_teacher, eval);
  if (!te.ok()) return Fail(te.status());
  std::printf("teacher on the %d evaluation roll-outs (seed %llu): ends upright in %.0f %%, "
              "reaches upright in %.0f %%, reward per step %.3f\n", eval.eval_rollouts,
              static_cast<unsigned long long>(eval.eval_seed),
              100 * te->metrics.upright_fraction, 100 * te->metrics.reached_fraction,
              te->mean_reward);
  std::printf("student: the learner's policy (%s) from %s (%d state dims), %d features, fitted "
              "with uniform weights to the teacher's increments; %d roll-outs per round, noise "
              "sd %g N m on the executed increments\n",
              LearnerMethodName(*method), absl::GetFlag(FLAGS_observation).c_str(),
              (*env)->observation_dim(), features, rollouts, noise);
  std::fflush(stdout);

  Rng rng(fo->seed + 3000000);
  std::vector<Rollout> data;
  std::shared_ptr<const Policy> student;
  for (int round = 1; round <= rounds; ++round) {
    const PrivilegedPolicy noisy_teacher(env->get(), teacher, noise);
    std::unique_ptr<FixedVariancePolicy> noisy_student;
    if (student) noisy_student = std::make_unique<FixedVariancePolicy>(student, noise * noise);
    const Policy& actor = student ? static_cast<const Policy&>(*noisy_student)
                                  : static_cast<const Policy&>(noisy_teacher);
    absl::StatusOr<std::vector<Rollout>> batch =
        LabelledRollouts(**env, actor, teacher, rollouts, rng);
    if (!batch.ok()) return Fail(batch.status());
    const double on_new = student ? RmsLabelError(*student, *batch) : 0.0;
    data.insert(data.end(), batch->begin(), batch->end());
    absl::StatusOr<ImitationFit> fit = FitToLabels(data, lo);
    if (!fit.ok()) return Fail(fit.status());
    student = fit->update.policy;
    const HyperParameters& h = fit->update.diagnostics.hyper;
    const MeanPolicy mean(student);
    absl::StatusOr<Evaluation> se = EvaluatePolicy(**env, mean, eval);
    if (!se.ok()) return Fail(se.status());
    std::printf("round %d: %zu roll-outs (%s), fit rms %.3f N m on them%s; policy bandwidths "
                "%s, prior sd %.3g, noise sd %.3g%s, %.1f s; mean policy ends upright "
                "in %.0f %%, reaches upright in %.0f %%, reward per step %.3f\n",
                round, data.size(), round == 1 ? "the noisy teacher" : "+ the student's",
                fit->rms_error,
                student && round > 1 ? absl::StrCat(" (the previous student's error on the "
                                                    "new states: ", absl::SixDigits(on_new),
                                                    ")").c_str()
                                     : "",
                JoinNumbers(h.policy_bandwidths).c_str(), std::sqrt(h.policy_prior_variance),
                std::sqrt(h.policy_noise_variance),
                // sparse-gp's l_2 factor (FormatHyper's rule: shown where it is not 1)
                h.policy_ridge_factor == 1.0
                    ? ""
                    : absl::StrFormat(", ridge factor %.3g", h.policy_ridge_factor).c_str(),
                fit->update.diagnostics.seconds.total, 100 * se->metrics.upright_fraction,
                100 * se->metrics.reached_fraction, se->mean_reward);
    std::fflush(stdout);
  }
  if (!(*env)->status().ok()) return Fail((*env)->status());
  return 0;
}

// --controller=joint-dual: REPS with its dual on the joint state and its policy on
// --observation (robot_bridge/imitation.h, LearnWithJointDual), scored after every update.
int RunJointDual(RobotEnvironmentOptions o) {
  const int features = absl::GetFlag(FLAGS_features);
  const double epsilon = absl::GetFlag(FLAGS_epsilon);
  if (features < 1 || !(epsilon > 0.0) || !std::isfinite(epsilon) ||
      absl::GetFlag(FLAGS_eval_rollouts) < 1) {
    return Fail(absl::InvalidArgumentError(absl::StrCat(
        "--features is ", features, " (need >= 1), --epsilon ", epsilon,
        " (need finite > 0), --eval_rollouts ", absl::GetFlag(FLAGS_eval_rollouts),
        " (need >= 1)")));
  }
  absl::StatusOr<LearnerMethod> method = PolicyMethodFromFlag();
  if (!method.ok()) return Fail(method.status());
  SplitLearningOptions so;
  so.iterations = absl::GetFlag(FLAGS_iterations);
  if (absl::Status s = so.Validate(); !s.ok()) return Fail(s);
  const uint64_t seed = absl::GetFlag(FLAGS_seed);
  // The joint-state layout from a joints environment of the same robot.
  o.observation = ObservationKind::kJoints;
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> joints_env = RobotEnvironment::Create(o);
  if (!joints_env.ok()) return Fail(joints_env.status());
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env = ObservationEnvironment(o);
  if (!env.ok()) return Fail(env.status());
  auto learner_options = [&](const Environment& e, uint64_t stream, LearnerMethod m) {
    LearnerOptions lo = StudentLearnerOptions(e, m);
    lo.epsilon = epsilon;
    lo.seed = 2 * seed + stream;
    return lo;
  };
  absl::StatusOr<Learner> joint_learner =
      Learner::Create(learner_options(**joints_env, 1, LearnerMethod::kFeatures));
  absl::StatusOr<Learner> observation_learner =
      Learner::Create(learner_options(**env, 2, *method));
  if (!joint_learner.ok()) return Fail(joint_learner.status());
  if (!observation_learner.ok()) return Fail(observation_learner.status());
  const ExperimentOptions eval = EvaluationFromFlags();
  std::printf("joint dual: the dual (V, the embedding, the weights) on the joint state, the "
              "policy (%s) on %s (%d dims) fitted with its weights; %d features, epsilon %g, %d "
              "+ %d per iteration roll-outs, window %d, %d iterations, exploration sd %g N m, seed "
              "%llu; evaluation: the mean policy on %d roll-outs (seed %llu)\n",
              LearnerMethodName(*method), absl::GetFlag(FLAGS_observation).c_str(),
              (*env)->observation_dim(), features, epsilon, so.initial_rollouts,
              so.rollouts_per_iteration, so.window_rollouts,
              so.iterations, so.exploration_std, static_cast<unsigned long long>(seed),
              eval.eval_rollouts, static_cast<unsigned long long>(eval.eval_seed));
  std::fflush(stdout);
  Rng rng(seed);
  const absl::Status run = LearnWithJointDual(
      **env, *joint_learner, *observation_learner, so, rng,
      [&](const SplitIteration& it) -> absl::Status {
        ASSIGN_OR_RETURN(const Evaluation e,
                         EvaluatePolicy(**env, MeanPolicy(it.current), eval));
        const std::string policy =
            it.policy_updated
                ? absl::StrCat("policy bw ", JoinNumbers(it.policy.hyper.policy_bandwidths),
                               ", noise sd ",
                               absl::SixDigits(std::sqrt(it.policy.hyper.policy_noise_variance)))
                : absl::StrCat("the dual had no solution (", it.dual.dual.message,
                               "): the previous policy kept");
        std::printf("iteration %d: window reward per step %.3f | dual eta %.3g kl %.3f ess %.0f, "
                    "V bw %s | %s | %.1f + %.1f s | mean policy ends upright in %.0f %%, "
                    "reaches upright in %.0f %%\n",
                    it.iteration, it.window_reward, it.dual.dual.eta, it.dual.dual.kl,
                    it.dual.dual.ess, JoinNumbers(it.dual.hyper.value_bandwidths).c_str(),
                    policy.c_str(), it.dual.seconds.total, it.policy.seconds.total,
                    100 * e.metrics.upright_fraction, 100 * e.metrics.reached_fraction);
        std::fflush(stdout);
        return absl::OkStatus();
      });
  if (!run.ok()) return Fail(run);
  if (!(*env)->status().ok()) return Fail((*env)->status());
  return 0;
}

int Run() {
  // Checked first, each naming itself (before, --radius=nan was accepted, --frame_jitter_ms=nan
  // was reported as "jitter is inf", and --steps=0 got a message about --episodes).
  if (const double r = absl::GetFlag(FLAGS_radius); !(r > 0.0 && r < 3.15)) {
    std::fprintf(stderr, "reps-swingup-probe: --radius is %g; need (0, pi] rad\n", r);
    return 2;
  }
  const double jitter_ms = absl::GetFlag(FLAGS_frame_jitter_ms);
  if (!(jitter_ms >= 0.0 && std::isfinite(jitter_ms))) {
    std::fprintf(stderr, "reps-swingup-probe: --frame_jitter_ms is %g; need finite >= 0\n",
                 jitter_ms);
    return 2;
  }
  if (absl::GetFlag(FLAGS_steps) < 1) {
    std::fprintf(stderr, "reps-swingup-probe: --steps is %d; need >= 1\n",
                 absl::GetFlag(FLAGS_steps));
    return 2;
  }
  RobotEnvironmentOptions o;
  o.observation = ObservationKind::kJoints;
  o.robot.pendulum.torque_limit = absl::GetFlag(FLAGS_torque_limit);
  o.robot.pendulum.drive_inertia = absl::GetFlag(FLAGS_drive_inertia);
  o.camera.jitter = absl::Milliseconds(absl::GetFlag(FLAGS_frame_jitter_ms));
  o.max_increment = absl::GetFlag(FLAGS_max_increment);
  o.steps_per_rollout = absl::GetFlag(FLAGS_steps);
  if (const std::string list = absl::GetFlag(FLAGS_start_angles); !list.empty()) {
    absl::StatusOr<std::vector<double>> angles = ParseStartAngles(list, ',');
    if (!angles.ok()) {
      std::fprintf(stderr, "reps-swingup-probe: --start_angles: %s\n",
                   std::string(angles.status().message()).c_str());
      return 2;
    }
    o.start_angles = *std::move(angles);
  }
  const std::string preset = absl::GetFlag(FLAGS_safety);
  absl::StatusOr<SafetyFeedbackOptions> f = FeedbackPreset(preset, o.robot.pendulum);
  if (!f.ok()) {
    std::fprintf(stderr, "reps-swingup-probe: --safety: %s\n", f.status().ToString().c_str());
    return 2;
  }
  o.feedback = *f;
  if (absl::GetFlag(FLAGS_max_velocity) != 0.0) o.feedback.max_velocity = absl::GetFlag(FLAGS_max_velocity);
  if (absl::GetFlag(FLAGS_min_velocity) != 0.0) o.feedback.min_velocity = absl::GetFlag(FLAGS_min_velocity);
  const int episodes = absl::GetFlag(FLAGS_episodes);
  const int last_steps = absl::GetFlag(FLAGS_last_steps);
  if (episodes < 1 || last_steps < 1 || last_steps > o.steps_per_rollout) {
    std::fprintf(stderr, "reps-swingup-probe: --episodes is %d (need >= 1), --last_steps %d "
                 "(need 1..--steps = %d)\n", episodes, last_steps, o.steps_per_rollout);
    return 2;
  }
  absl::StatusOr<std::unique_ptr<RobotEnvironment>> env = RobotEnvironment::Create(o);
  if (!env.ok()) {
    std::fprintf(stderr, "reps-swingup-probe: %s\n", env.status().ToString().c_str());
    return 2;
  }
  RobotEnvironment& e = **env;
  // The set-up first, so that a saved log says what it measured.
  const RobotPendulumOptions& rp = o.robot.pendulum;
  // The model's own inertia (its options were accepted with the environment's).
  const double total_inertia = RobotPendulum::Create(rp)->inertia();
  const std::string motor =
      o.feedback.in_servo_loop
          ? absl::StrCat("commanded torque within +-", o.feedback.command_limit,
                         " N m, drive peak ", o.feedback.max_abs_torque, " N m")
          : absl::StrCat("motor ", rp.torque_limit, " N m");
  std::printf("simulated robot: %s, inertia %.3f kg m^2 (rod %.3f + drive %g), frame "
              "jitter +-%g ms, %d steps per roll-out, seed %llu\n",
              motor.c_str(), total_inertia, total_inertia - rp.drive_inertia, rp.drive_inertia,
              absl::ToDoubleMilliseconds(o.camera.jitter), o.steps_per_rollout,
              static_cast<unsigned long long>(absl::GetFlag(FLAGS_seed)));
  const std::string controller = absl::GetFlag(FLAGS_controller);
  const int validation = absl::GetFlag(FLAGS_cem_validation);
  if ((controller == "cem" || controller == "cem-feedback" || controller == "imitate") &&
      validation < 0) {
    std::fprintf(stderr, "reps-swingup-probe: --cem_validation is %d, need >= 0\n", validation);
    return 2;
  }
  if (controller == "cem") {
    SwingUpPlannerOptions po;
    po.iterations = absl::GetFlag(FLAGS_cem_iterations);
    po.radius = absl::GetFlag(FLAGS_radius);
    po.last_steps = last_steps;
    po.timing_draws = absl::GetFlag(FLAGS_cem_timings);
    std::printf("feedback %s: cross-entropy search, %d rounds x %d plans of %d increments "
                "(|u| <= %g N m), per start angle, each plan scored on %d frame timing(s)\n",
                preset.c_str(), po.iterations, po.population, o.steps_per_rollout,
                o.max_increment, po.timing_draws);
    int feasible = 0, replays_upright = 0;
    const uint64_t seed = absl::GetFlag(FLAGS_seed);
    for (size_t k = 0; k < o.start_angles.size(); ++k) {
      const uint64_t timing_seed = seed + k;
      absl::StatusOr<SwingUpPlan> plan = PlanSwingUp(o, o.start_angles[k], timing_seed, po);
      if (!plan.ok()) {
        std::fprintf(stderr, "reps-swingup-probe: %s\n", plan.status().ToString().c_str());
        return plan.status().code() == absl::StatusCode::kInvalidArgument ? 2 : 1;
      }
      feasible += plan->ends_upright(last_steps);
      std::string carried;
      if (validation > 0) {
        // Fresh timings: none of any start's search draws (seed + k + j, j < 100).
        std::vector<uint64_t> fresh;
        for (int j = 0; j < validation; ++j) fresh.push_back(seed + 1000000 + 1000 * k + j);
        absl::StatusOr<int> up = CountUprightReplays(o, o.start_angles[k], plan->increments,
                                                     fresh, po);
        if (!up.ok()) {
          std::fprintf(stderr, "reps-swingup-probe: %s\n", up.status().ToString().c_str());
          return 1;
        }
        replays_upright += *up;
        carried = absl::StrCat("; on ", validation, " fresh frame timings it ends upright in ",
                               *up);
      }
      std::printf("start %.3f: best plan upright in %d of the last %d steps, closest %.3f rad, "
                  "%s, ends upright in %d of its %d search timing(s)%s\n", o.start_angles[k],
                  plan->upright_tail, last_steps, plan->closest,
                  plan->faulted ? "drive fault" : "no fault", plan->upright_draws,
                  po.timing_draws, carried.c_str());
      std::fflush(stdout);
    }
    std::printf("%d of %zu start angles have a fault-free plan that ends upright (last %d "
                "steps within %g rad)\n", feasible, o.start_angles.size(), last_steps,
                absl::GetFlag(FLAGS_radius));
    if (validation > 0) {
      std::printf("replayed open-loop on fresh frame timings: %d of %zu end upright\n",
                  replays_upright, validation * o.start_angles.size());
    }
    return 0;
  }
  if (controller == "cem-feedback") return RunFeedbackSearch(o, preset, last_steps, validation);
  if (controller == "imitate") return RunImitation(o, preset, last_steps, validation);
  if (controller == "joint-dual") return RunJointDual(o);
  if (controller != "heuristic") {
    std::fprintf(stderr, "reps-swingup-probe: --controller='%s' is unknown; valid: heuristic, "
                 "cem, cem-feedback, imitate, joint-dual\n", controller.c_str());
    return 2;
  }
  // The rod's constants, from the same options the environment simulates.
  absl::StatusOr<RobotPendulum> rod = RobotPendulum::Create(o.robot.pendulum);
  if (!rod.ok()) {
    std::fprintf(stderr, "reps-swingup-probe: %s\n", rod.status().ToString().c_str());
    return 2;
  }
  const double inertia = rod->inertia();
  const double gravity = rod->gravity_torque();  // m g L/2
  const double tmax = o.robot.pendulum.torque_limit;
  const double radius = absl::GetFlag(FLAGS_radius);
  std::printf("feedback %s: velocity bounds [%g, %g] rad/s; motor %g N m; |u| <= %g N m/step; "
              "%d steps of ~0.1 s\n", preset.c_str(), o.feedback.min_velocity,
              o.feedback.max_velocity, tmax, o.max_increment, o.steps_per_rollout);
  Rng rng(absl::GetFlag(FLAGS_seed));
  int reached = 0, ended = 0;
  double first_sum = 0.0;
  for (int ep = 0; ep < episodes; ++ep) {
    Eigen::VectorXd obs = e.Reset(rng);
    const double start = obs(0);
    int first = -1, upright_tail = 0;
    double fastest = 0.0, closest = 1e9;
    const int64_t faults_before = e.fault_count();
    for (int t = 0; t < o.steps_per_rollout; ++t) {
      const double th = obs(0), w = obs(1), tau_prev = obs(2);
      const double energy = 0.5 * inertia * w * w + gravity * std::cos(th);  // 0 rad upright
      double target;
      if (std::abs(th) < 0.5 && std::abs(w) < 2.5) {
        target = -6.0 * th - 1.5 * w;  // balance
      } else if (w == 0.0) {
        target = tmax;  // start the first swing toward upright (the left half)
      } else {
        target = (energy < gravity ? tmax : -tmax) * (w > 0.0 ? 1.0 : -1.0);  // pump
      }
      Eigen::VectorXd u(1);
      u(0) = std::clamp(target - tau_prev, -o.max_increment, o.max_increment);
      obs = e.Step(u, rng).observation;
      fastest = std::max(fastest, std::abs(obs(1)));
      closest = std::min(closest, std::abs(obs(0)));
      if (first < 0 && std::abs(obs(0)) < radius) first = t + 1;
      if (t >= o.steps_per_rollout - last_steps) upright_tail += std::abs(obs(0)) < radius;
      if (absl::GetFlag(FLAGS_verbose) && ep == 0) {
        std::printf("  step %2d theta %7.3f theta_dot %6.3f torque %6.3f\n", t + 1, obs(0),
                    obs(1), obs(2));
      }
    }
    if (first >= 0) {
      ++reached;
      first_sum += first;
    }
    if (upright_tail == last_steps) ++ended;
    std::printf("roll-out %2d: start %.3f, closest to upright %.3f rad, first upright at step %d, "
                "fastest %.2f rad/s, faults %lld\n", ep, start, closest, first, fastest,
                static_cast<long long>(e.fault_count() - faults_before));
  }
  if (!e.status().ok()) {
    std::fprintf(stderr, "reps-swingup-probe: %s\n", e.status().ToString().c_str());
    return 1;
  }
  std::printf("reached upright in %d of %d roll-outs (mean first step %.1f), upright at the end "
              "(last %d steps) in %d of %d, drive faults %lld\n", reached, episodes,
              reached ? first_sum / reached : -1.0, last_steps, ended, episodes,
              static_cast<long long>(e.fault_count()));
  return 0;
}

}  // namespace
}  // namespace reps

int main(int argc, char** argv) {
  absl::SetProgramUsageMessage(
      "can the simulated robot be swung up within one roll-out under the bridge's constraints "
      "(a hand-written controller, searched plans or feedbacks), and can the learner's policy "
      "do it from vision when fitted to such a feedback? (a diagnostic; see "
      "robot_bridge/README.md)\n"
      "Exit status: 0 done (the answer is in the output); 1 an error; 2 a bad flag value. The "
      "flag parser itself exits 1 on an unknown or malformed flag and after --help.");
  reps::LimitHelpToFlagsFrom({"swingup_probe_main.cc"}, "reps-swingup-probe");
  reps::ParseFlagsOnly(argc, argv, "reps-swingup-probe", 2);
  return reps::Run();
}
