#pragma once
// The trainer: N batched agents act in an environment, their transitions fill the replay
// buffer, and the learner takes gradient steps; every eval_every transitions the policy is
// evaluated at a list of alphas.
//
// Exploration (Algorithm 1): before warmup_steps transitions, uniform random actions; then
// the stochastic policy, with alpha drawn per agent per environment step from the learner's
// distribution (MAS) or the learner's own alpha (SACV0 / SACV1). Under Proj([0, c]) each
// agent instead holds one alpha per episode, so that its finished episodes are
// (alpha, discounted regular return) pairs for the V(alpha) fit (mas/alpha_value.hpp).
//
// Evaluation at each alpha: eval_episodes agents run one episode each with the
// deterministic policy tanh(mean) and one with the stochastic policy; each pass records the
// regular return, the environment's success rate and episode metrics where it has them
// (EvalPass), and the stochastic pass also the entropic value sum_t gamma^t H_t, with H_t
// estimated by -log pi(a_t|s_t). The training environment is built with EnvRole::kTrain and
// num_agents agents, the evaluation one with EnvRole::kEval and eval_episodes agents.
//
// Every random draw is keyed by the seed, so a run is bitwise the same on any number of
// threads, and checkpoint_records() holds everything a resumed run needs to continue
// bitwise as if never stopped.

#include "batch_env/batch_env.hpp"
#include "batch_env/registry.hpp"
#include "mas/alpha_value.hpp"
#include "mas/core_loan.hpp"
#include "mas/evaluation.hpp"
#include "mas/replay.hpp"
#include "mas/sac.hpp"
#include "nn/serialize.hpp"

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <vector>

namespace mas {

// Every registered environment's keys at their defaults, by environment name.
std::map<std::string, env::EnvParams> default_env_params();

struct TrainConfig {
  std::string env = "toyhop";
  std::size_t num_agents = 64;
  // Every registered environment's keys (`[<env>]` sections), by environment name; the
  // trainer builds env with env_params.at(env).
  std::map<std::string, env::EnvParams> env_params = default_env_params();
  uint64_t seed = 1;
  uint64_t total_steps = 50000;  // transitions (agent-steps) to collect
  uint64_t warmup_steps = 2000;  // transitions with uniform random actions
  double replay_ratio = 1.0;     // gradient updates per transition collected
  std::size_t replay_capacity = 1000000;
  uint64_t eval_every = 5000;  // transitions between evaluations
  std::size_t eval_episodes = 32;
  std::vector<float> eval_alphas;  // empty: MAS at 0 and its distribution's mean, SAC at its alpha
  SacConfig sac;                   // obs_dim and act_dim are taken from the environment
  // Proj([0, c]) only: refit V(alpha) and reshape the distribution every proj_refresh_every
  // updates, with proj_fit_steps Adam steps over the last proj_pairs (alpha, return) pairs.
  uint64_t proj_refresh_every = 1000;
  std::size_t proj_fit_steps = 200;
  std::size_t proj_pairs = 8192;

  // Throws std::invalid_argument naming the field and its value.
  void validate() const;
};

// The keys run.* and proj.* (names with their section), in the order configs list them; the
// bounds TrainConfig::validate() checks. The sac.* keys are sac_keys(), the environments'
// their registry entries'.
const std::vector<env::FieldKey<TrainConfig>>& train_keys();

// Where the training time since the last evaluation went, in seconds: acting (the policy,
// or the warm-up's uniform actions), the environments' step (the car's rays included),
// the replay buffer (adding the step's transitions, sampling minibatches) and the updates
// (sampling excluded). A timing only: not checkpointed, restarted where a run resumes.
struct StageSeconds {
  double act = 0, env = 0, replay = 0, update = 0;
};

struct EvalRow {
  uint64_t env_steps = 0;
  double wall_s = 0;
  float alpha_eval = 0;
  EvalPass deterministic;     // tanh(mean): metrics.csv's regular_return, success_rate, ...
  EvalPass stochastic;        // a ~ pi(.|s; alpha): stochastic_return, stochastic_* columns
  double entropic_value = 0;  // stochastic policy, sum_t gamma^t (-log pi), mean over episodes
  UpdateStats train;          // averaged over the updates since the last evaluation
  double train_alpha = 0;     // the learner's current alpha (SACV1: learned)
  double env_steps_per_s = 0;
  double updates_per_s = 0;
  StageSeconds stages;  // since the previous row's evaluation
  uint64_t updates = 0;
  uint64_t faults = 0;
};

// The trainer's progress, which the checkpoint holds as two records: "trainer.counters" and
// "trainer.sums", each one array (one span), read and written through the names below.
class TrainerProgress {
 public:
  // Counted since the run began: transitions collected, gradient updates taken, steps of the
  // whole batch, evaluations made.
  uint64_t& env_steps() { return counters_[0]; }
  uint64_t& updates() { return counters_[1]; }
  uint64_t& batch_steps() { return counters_[2]; }
  uint64_t& evaluations() { return counters_[3]; }
  uint64_t env_steps() const { return counters_[0]; }
  uint64_t updates() const { return counters_[1]; }
  uint64_t batch_steps() const { return counters_[2]; }
  uint64_t evaluations() const { return counters_[3]; }

  // The updates since the last evaluation: add() each, interval_mean() their mean (zero with
  // none), clear_interval() after an evaluation.
  void add(const UpdateStats& s);
  UpdateStats interval_mean() const;
  void clear_interval();

  // Carried across evaluations: the updates owed to the transitions collected (in [0, 1)
  // between two steps) and the training time of this run's earlier processes.
  double& credit() { return sums_[kCredit]; }
  double& wall_s() { return sums_[kWall]; }
  double credit() const { return sums_[kCredit]; }

  void append_records(std::vector<nn::Record>& records);

 private:
  // UpdateStats' fields in its order, then the update count, the credit and the wall time.
  enum Sum { kCritic, kActor, kAlphaLoss, kAlpha, kEntropy, kQ, kCount, kCredit, kWall, kSums };
  std::array<uint64_t, 4> counters_ = {};
  std::array<double, kSums> sums_ = {};
};

class Trainer {
 public:
  explicit Trainer(TrainConfig config);
  // Trains in env and evaluates in eval_env (eval_episodes agents) instead of the ones
  // config.env names; throws std::invalid_argument if their sizes do not fit the config.
  Trainer(TrainConfig config, std::unique_ptr<env::BatchEnv> env,
          std::unique_ptr<env::BatchEnv> eval_env);

  const TrainConfig& config() const { return config_; }
  // The evaluation environment's spec (its episode_metrics and success_metrics are each
  // EvalPass's env_metrics and success_metrics).
  const env::EnvSpec& env_spec() const { return evaluator_->spec(); }
  uint64_t env_steps() const { return progress_.env_steps(); }
  uint64_t updates() const { return progress_.updates(); }
  bool done() const { return env_steps() >= config_.total_steps; }
  // The files the run's environments were built from (BatchEnv::data_files: the training
  // environment's, then the evaluation's that it does not share), whose contents the run's
  // identity covers.
  std::vector<std::filesystem::path> data_files() const;

  struct Callbacks {
    std::function<void(const std::vector<EvalRow>&)> on_eval =
        {};  // then a checkpoint may be taken
    std::function<void(uint64_t steps, uint64_t total)> on_progress = {};
    std::function<bool()> should_stop = {};  // polled after every step
  };
  enum class RunEnd { kDone, kStopped };
  // Trains until total_steps, evaluating every eval_every transitions (and once at the end),
  // or until should_stop() says so: then it returns kStopped between two steps, where a
  // checkpoint continues the run exactly as if it had not stopped.
  RunEnd run(const Callbacks& callbacks);
  // One batched environment step of every agent and the gradient updates it pays for.
  void step() { collect_step(); }
  // From now on the gradient updates run in the loan's arena whenever it is open (a sweep's
  // idle cores, mas/core_loan.hpp); nullptr: in the caller's. The loan outlives the Trainer's
  // use of it.
  void lend_cores(CoreLoan* loan) { loan_ = loan; }

  // Evaluates the current policy at the given alphas (none: the configured ones). SACV0 and
  // SACV1 give one row at their own alpha, whatever alphas asks for.
  std::vector<EvalRow> evaluate();
  std::vector<EvalRow> evaluate(const std::vector<float>& alphas, const EvalObserver& observe = {});
  // The last evaluation run() made, made again: its episodes and noise follow from its number
  // and the policy, which no step has changed since (after a checkpoint of a finished run is
  // loaded). wall_s is the training time the checkpoint holds. For rebuilding a finished
  // run's summary; throws std::logic_error before any evaluation.
  std::vector<EvalRow> repeat_last_evaluation();

  // The whole state of the run: learner, replay buffer, environment, counters.
  std::vector<nn::Record> checkpoint_records();
  // Call after a checkpoint was loaded into the records of the last checkpoint_records().
  // Throws std::runtime_error if the loaded state cannot be a run's (a hostile or damaged
  // file whose checksum holds): counters, credit, buffer sizes, environment indices.
  void checkpoint_loaded();
  SacLearner& learner() { return *learner_; }

 private:
  void init(std::unique_ptr<env::BatchEnv> eval_env);  // all but env_, once it is built
  // The rows of evaluation number `evaluation` at alphas (none: the configured ones).
  std::vector<EvalRow> evaluate_at(const std::vector<float>& alphas, uint64_t evaluation,
                                   const EvalObserver& observe);
  // Throws std::invalid_argument, naming the keys and the bytes, where the replay buffer and
  // the networks would not fit in the machine's memory (the kernel would kill the process
  // when the run writes past what it has, possibly hours in, instead of failing now).
  void refuse_beyond_memory() const;
  void collect_step();
  void refresh_projection();
  bool projection() const {
    return config_.sac.mode == AlphaMode::kSampled &&
           config_.sac.alpha.kind == AlphaKind::kProjection;
  }
  // After a step: whether it crossed a multiple of eval_every transitions (evaluations come
  // every eval_every transitions, and once more at the end).
  bool evaluation_due() const;

  TrainConfig config_;
  std::unique_ptr<env::BatchEnv> env_;
  std::unique_ptr<env::StepOutput> out_;
  std::unique_ptr<Evaluator> evaluator_;  // its environment: eval_episodes agents
  std::unique_ptr<SacLearner> learner_;
  CoreLoan* loan_ = nullptr;
  std::unique_ptr<ReplayBuffer> buffer_;
  simd::Arena arena_;
  simd::MatView obs_, actions_, agent_alpha_;
  std::unique_ptr<AlphaValueModel> value_;                    // Proj only
  simd::MatView agent_return_, agent_discount_, next_alpha_;  // Proj only, (1 x ld)
  TrainerProgress progress_;
  StageSeconds stages_;  // since the last evaluation
};

}  // namespace mas
