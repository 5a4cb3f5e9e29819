#include "mas/trainer.hpp"

#include "mas/rng_purpose.hpp"
#include "simd/memory.hpp"

#include <fmt/core.h>
#include <fmt/ranges.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <stdexcept>

namespace mas {

namespace {

void copy_view(simd::ConstMatView src, simd::MatView dst) {
  for (std::size_t r = 0; r < src.rows; ++r)
    std::memcpy(dst.row(r), src.row(r), src.ld * sizeof(float));
}

}  // namespace

std::map<std::string, env::EnvParams> default_env_params() {
  std::map<std::string, env::EnvParams> params;
  for (const env::EnvEntry& e : env::env_registry())
    params.emplace(e.name, env::EnvParams(e.params));
  return params;
}

const std::vector<env::FieldKey<TrainConfig>>& train_keys() {
  using env::number_key;
  auto field = [](auto member) {
    return [member](auto& c) -> auto& {
      return c.*member;
    };
  };
  constexpr double kMaxU = 9.0e15;  // counts a double holds exactly
  static const std::vector<env::FieldKey<TrainConfig>> keys = {
      env::text_key<TrainConfig>("run.env",
                                 fmt::format("environment: {}", fmt::join(env::env_names(), ", ")),
                                 field(&TrainConfig::env), env::env_names()),
      number_key<TrainConfig>("run.seed", "random seed of everything", field(&TrainConfig::seed), 0,
                              kMaxU),
      number_key<TrainConfig>("run.num_agents", "agents stepped together",
                              field(&TrainConfig::num_agents), 1, 1 << 20),
      number_key<TrainConfig>("run.total_steps", "transitions (agent-steps) to collect",
                              field(&TrainConfig::total_steps), 1, kMaxU),
      number_key<TrainConfig>("run.warmup_steps", "transitions of uniform random actions first",
                              field(&TrainConfig::warmup_steps), 0, kMaxU),
      number_key<TrainConfig>("run.replay_ratio", "gradient updates per transition",
                              field(&TrainConfig::replay_ratio), 1e-6, 1024),
      number_key<TrainConfig>("run.replay_capacity", "transitions the replay buffer holds",
                              field(&TrainConfig::replay_capacity), 1, 1e8),
      number_key<TrainConfig>("run.eval_every", "transitions between evaluations",
                              field(&TrainConfig::eval_every), 1, kMaxU),
      number_key<TrainConfig>("run.eval_episodes", "episodes per evaluated alpha",
                              field(&TrainConfig::eval_episodes), 1, 65536),
      env::list_key<TrainConfig>("run.eval_alphas",
                                 "alphas MAS is evaluated at ([] = 0 and the mean)",
                                 field(&TrainConfig::eval_alphas), 0, kMaxAlpha, 0),
      number_key<TrainConfig>("proj.refresh_every", "Proj: updates between refits of V(alpha)",
                              field(&TrainConfig::proj_refresh_every), 1, kMaxU),
      number_key<TrainConfig>("proj.fit_steps", "Proj: Adam steps per refit",
                              field(&TrainConfig::proj_fit_steps), 0, 1e7),
      number_key<TrainConfig>("proj.pairs", "Proj: (alpha, return) pairs kept for the fit",
                              field(&TrainConfig::proj_pairs), 1, 1e8),
  };
  return keys;
}

void TrainConfig::validate() const {
  auto bad = [](const std::string& what) { throw std::invalid_argument("train: " + what); };
  env::check_fields(train_keys(), *this, "");
  if (!env_params.contains(env)) bad(fmt::format("env_params holds no keys of env '{}'", env));
  if (replay_capacity < num_agents)
    bad(fmt::format("replay_capacity ({}) must hold one step of all {} agents", replay_capacity,
                    num_agents));
  if (sac.batch > replay_capacity)
    bad(
        fmt::format("sac.batch ({}) must fit in the replay buffer (run.replay_capacity {}), or no "
                    "update ever runs",
                    sac.batch, replay_capacity));
  // The buffer holds every transition collected (up to its capacity, which holds a batch):
  // a run shorter than one minibatch never updates.
  const uint64_t collected = (total_steps + num_agents - 1) / num_agents * num_agents;
  if (collected < sac.batch)
    bad(
        fmt::format("total_steps ({}) ends the run before its first update: updates start once "
                    "the replay buffer holds sac.batch ({}) transitions",
                    total_steps, sac.batch));
}

Trainer::Trainer(TrainConfig config) : config_(std::move(config)) {
  config_.validate();
  const env::EnvParams& params = config_.env_params.at(config_.env);
  env_ = env::make_env(config_.env, config_.num_agents, params, env::EnvRole::kTrain);
  init(env::make_env(config_.env, config_.eval_episodes, params, env::EnvRole::kEval));
}

Trainer::Trainer(TrainConfig config, std::unique_ptr<env::BatchEnv> env,
                 std::unique_ptr<env::BatchEnv> eval_env)
    : config_(std::move(config)), env_(std::move(env)) {
  config_.validate();
  init(std::move(eval_env));
}

void Trainer::init(std::unique_ptr<env::BatchEnv> eval_env) {
  if (!env_ || !eval_env) throw std::invalid_argument("train: a trainer needs both environments");
  const env::EnvSpec& spec = env_->spec();
  const env::EnvSpec& eval_spec = eval_env->spec();
  if (env_->num_agents() != config_.num_agents || eval_env->num_agents() != config_.eval_episodes)
    throw std::invalid_argument(fmt::format(
        "train: the environments have {} and {} agents; num_agents is {}, eval_episodes {}",
        env_->num_agents(), eval_env->num_agents(), config_.num_agents, config_.eval_episodes));
  if (eval_spec.start_cycle > 0 && config_.eval_episodes % eval_spec.start_cycle != 0)
    throw std::invalid_argument(fmt::format(
        "run.eval_episodes = {}: {}'s evaluation starts its episodes on its {} routes in turn, "
        "so it evaluates each route equally often only for a multiple of {}",
        config_.eval_episodes, spec.name, eval_spec.start_cycle, eval_spec.start_cycle));
  if (eval_spec.obs_dim != spec.obs_dim || eval_spec.act_dim != spec.act_dim)
    throw std::invalid_argument(
        fmt::format("train: {}'s evaluation environment has obs_dim {} and act_dim {}, its "
                    "training one {} and {}",
                    spec.name, eval_spec.obs_dim, eval_spec.act_dim, spec.obs_dim, spec.act_dim));
  config_.sac.obs_dim = spec.obs_dim;
  config_.sac.act_dim = spec.act_dim;
  refuse_beyond_memory();
  const std::size_t act_batch = std::max(config_.num_agents, config_.eval_episodes);
  learner_ = std::make_unique<SacLearner>(config_.sac, config_.seed, act_batch);
  buffer_ = std::make_unique<ReplayBuffer>(spec.obs_dim, spec.act_dim, config_.replay_capacity);
  out_ = std::make_unique<env::StepOutput>(spec, config_.num_agents);
  evaluator_ = std::make_unique<Evaluator>(std::move(eval_env), config_.seed, config_.sac.gamma);
  obs_ = arena_.alloc<float>(spec.obs_dim, config_.num_agents);
  actions_ = arena_.alloc<float>(spec.act_dim, config_.num_agents);
  agent_alpha_ = arena_.alloc<float>(1, config_.num_agents);
  env_->reset(RunSeeds{config_.seed}.training(), *out_);
  if (projection()) {
    value_ = std::make_unique<AlphaValueModel>(
        config_.sac.conditioning,
        std::vector<std::size_t>(AlphaValueModel::kHidden.begin(), AlphaValueModel::kHidden.end()),
        config_.proj_pairs, AlphaValueModel::kBatch, RunSeeds{config_.seed}.alpha_value_init());
    agent_return_ = arena_.alloc<float>(1, config_.num_agents);
    agent_discount_ = arena_.alloc<float>(1, config_.num_agents);
    next_alpha_ = arena_.alloc<float>(1, config_.num_agents);
    std::fill(agent_discount_.data, agent_discount_.data + agent_discount_.ld, 1.0f);
    learner_->alpha_distribution().sample(simd::Rng{RunSeeds{config_.seed}.training()},
                                          {purpose(Purpose::kEpisodeAlpha), ~0u}, agent_alpha_.data,
                                          config_.num_agents);
  }
}

void TrainerProgress::add(const UpdateStats& s) {
  sums_[kCritic] += s.critic_loss;
  sums_[kActor] += s.actor_loss;
  sums_[kAlphaLoss] += s.alpha_loss;
  sums_[kAlpha] += s.alpha;
  sums_[kEntropy] += s.entropy;
  sums_[kQ] += s.q;
  sums_[kCount] += 1;
}

UpdateStats TrainerProgress::interval_mean() const {
  const double count = std::max(1.0, sums_[kCount]);
  return {sums_[kCritic] / count, sums_[kActor] / count,   sums_[kAlphaLoss] / count,
          sums_[kAlpha] / count,  sums_[kEntropy] / count, sums_[kQ] / count};
}

void TrainerProgress::clear_interval() {
  for (int k = kCritic; k <= kCount; ++k)
    sums_[k] = 0;
}

void TrainerProgress::append_records(std::vector<nn::Record>& records) {
  records.push_back({"trainer.counters", std::span<uint64_t>(counters_)});
  records.push_back({"trainer.sums", std::span<double>(sums_)});
}

bool Trainer::evaluation_due() const {
  return env_steps() / config_.eval_every > (env_steps() - config_.num_agents) / config_.eval_every;
}

// Proj: V(alpha) refitted on the pairs so far, and P reshaped by |dV/dalpha| on the grid.
void Trainer::refresh_projection() {
  const uint64_t refresh = updates() / config_.proj_refresh_every;
  value_->fit(simd::Rng{RunSeeds{config_.seed}.training()}, static_cast<uint32_t>(refresh),
              config_.proj_fit_steps);
  AlphaDistribution& dist = learner_->alpha_distribution();
  dist.set_projection(value_->values(dist.grid()));
}

std::vector<std::filesystem::path> Trainer::data_files() const {
  std::vector<std::filesystem::path> files = env_->data_files();
  for (const std::filesystem::path& f : evaluator_->data_files())
    if (std::find(files.begin(), files.end(), f) == files.end()) files.push_back(f);
  return files;
}

void Trainer::refuse_beyond_memory() const {
  constexpr double kGiB = 1024.0 * 1024.0 * 1024.0;
  const double memory = double(simd::physical_memory_bytes());
  const double replay =
      ReplayBuffer::bytes_for(config_.sac.obs_dim, config_.sac.act_dim, config_.replay_capacity);
  const double networks = SacLearner::network_bytes(config_.sac);
  if (memory > 0 && replay + networks > memory)
    throw std::invalid_argument(fmt::format(
        "train: the replay buffer (run.replay_capacity = {} transitions of {} floats: {:.1f} GiB) "
        "and the networks (sac.hidden = [{}]: {:.1f} GiB) need more than this machine's {:.1f} "
        "GiB of memory",
        config_.replay_capacity,
        ReplayBuffer::record_floats(config_.sac.obs_dim, config_.sac.act_dim), replay / kGiB,
        fmt::join(config_.sac.hidden, ", "), networks / kGiB, memory / kGiB));
}

// One batched step of every agent, and the gradient updates it pays for.
void Trainer::collect_step() {
  using Clock = std::chrono::steady_clock;
  const auto seconds_since = [](Clock::time_point t) {
    return std::chrono::duration<double>(Clock::now() - t).count();
  };
  const std::size_t n = config_.num_agents;
  const simd::Rng rng{RunSeeds{config_.seed}.training()};
  const auto step = static_cast<uint32_t>(progress_.batch_steps());
  auto start = Clock::now();
  copy_view(out_->obs, obs_);
  if (env_steps() < config_.warmup_steps) {
    simd::fill_uniform(rng, {purpose(Purpose::kWarmupAction), step}, actions_);
    for (std::size_t r = 0; r < actions_.rows; ++r)
      for (std::size_t i = 0; i < actions_.ld; ++i)
        actions_(r, i) = 2.0f * actions_(r, i) - 1.0f;
  } else {
    if (!projection())
      learner_->alpha_distribution().sample(rng, {purpose(Purpose::kExploreAlpha), step},
                                            agent_alpha_.data, n);
    learner_->policy().act(obs_, agent_alpha_.data, n, ActionChoice::kSample, rng, step, actions_);
  }
  const bool policy_acted = env_steps() >= config_.warmup_steps;
  stages_.act += seconds_since(start);
  start = Clock::now();
  env_->step(actions_, *out_);
  stages_.env += seconds_since(start);
  start = Clock::now();
  buffer_->add(obs_, actions_, out_->reward, out_->final_obs, out_->terminated, n,
               out_->faulted.data);
  stages_.replay += seconds_since(start);
  progress_.env_steps() += n;
  progress_.batch_steps() += 1;
  if (projection()) {
    // Each finished episode is one (alpha, discounted return) pair; the agent then draws the
    // alpha of its next episode.
    learner_->alpha_distribution().sample(rng, {purpose(Purpose::kEpisodeAlpha), step},
                                          next_alpha_.data, n);
    for (std::size_t i = 0; i < n; ++i) {
      agent_return_(0, i) += agent_discount_(0, i) * out_->reward(0, i);
      agent_discount_(0, i) *= config_.sac.gamma;
      if (out_->terminated(0, i) == 0.0f && out_->truncated(0, i) == 0.0f) continue;
      if (policy_acted && out_->faulted(0, i) == 0.0f)
        value_->add(agent_alpha_(0, i), agent_return_(0, i));
      agent_return_(0, i) = 0.0f;
      agent_discount_(0, i) = 1.0f;
      agent_alpha_(0, i) = next_alpha_(0, i);
    }
  }
  if (env_steps() < config_.warmup_steps || buffer_->size() < config_.sac.batch) return;
  progress_.credit() += config_.replay_ratio * static_cast<double>(n);
  start = Clock::now();
  const auto updates_paid = [&] {
    while (progress_.credit() >= 1.0) {
      progress_.add(learner_->update(*buffer_, static_cast<uint32_t>(progress_.updates())));
      progress_.credit() -= 1.0;
      progress_.updates() += 1;
      if (projection() && updates() % config_.proj_refresh_every == 0 && value_->size() > 0)
        refresh_projection();
    }
  };
  if (loan_ != nullptr && loan_->is_open())
    loan_->arena().execute(updates_paid);
  else
    updates_paid();
  const double sampling = learner_->take_sample_seconds();
  stages_.replay += sampling;
  stages_.update += seconds_since(start) - sampling;
}

Trainer::RunEnd Trainer::run(const Callbacks& callbacks) {
  using Clock = std::chrono::steady_clock;
  auto start = Clock::now();
  uint64_t steps_at_eval = env_steps(), updates_at_eval = updates();
  double wall_at_eval = progress_.wall_s();
  auto wall = [&] {
    return progress_.wall_s() + std::chrono::duration<double>(Clock::now() - start).count();
  };
  while (!done()) {
    collect_step();
    if (callbacks.on_progress) callbacks.on_progress(env_steps(), config_.total_steps);
    if (!evaluation_due() && !done()) {
      if (callbacks.should_stop && callbacks.should_stop()) {
        progress_.wall_s() = wall();
        return RunEnd::kStopped;
      }
      continue;
    }
    const double train_s = wall() - wall_at_eval;
    std::vector<EvalRow> rows = evaluate();
    const UpdateStats interval = progress_.interval_mean();
    for (EvalRow& row : rows) {
      row.wall_s = wall();
      row.train = interval;
      row.env_steps_per_s = double(env_steps() - steps_at_eval) / std::max(1e-9, train_s);
      row.updates_per_s = double(updates() - updates_at_eval) / std::max(1e-9, train_s);
      row.stages = stages_;
    }
    stages_ = {};
    progress_.clear_interval();
    progress_.evaluations() += 1;
    progress_.wall_s() = wall();
    steps_at_eval = env_steps();
    updates_at_eval = updates();
    wall_at_eval = progress_.wall_s();
    if (callbacks.on_eval) callbacks.on_eval(rows);
    start = Clock::now();  // writing metrics and the checkpoint does not count as training
    if (!done() && callbacks.should_stop && callbacks.should_stop()) return RunEnd::kStopped;
  }
  return RunEnd::kDone;
}

std::vector<EvalRow> Trainer::evaluate() {
  return evaluate({});
}

std::vector<EvalRow> Trainer::evaluate(const std::vector<float>& alphas,
                                       const EvalObserver& observe) {
  return evaluate_at(alphas, progress_.evaluations(), observe);
}

std::vector<EvalRow> Trainer::repeat_last_evaluation() {
  if (progress_.evaluations() == 0)
    throw std::logic_error("repeat_last_evaluation: the run has not evaluated yet");
  std::vector<EvalRow> rows = evaluate_at({}, progress_.evaluations() - 1, {});
  for (EvalRow& row : rows)
    row.wall_s = progress_.wall_s();
  return rows;
}

std::vector<EvalRow> Trainer::evaluate_at(const std::vector<float>& alphas, uint64_t evaluation,
                                          const EvalObserver& observe) {
  const std::vector<AlphaEvaluation> evaluated =
      evaluator_->evaluate(learner_->policy(),
                           eval_alphas_for(config_.sac.mode == AlphaMode::kSampled, alphas,
                                           config_.eval_alphas, learner_->current_alpha()),
                           evaluation, observe);
  std::vector<EvalRow> rows;
  for (const AlphaEvaluation& e : evaluated) {
    EvalRow row;
    row.env_steps = env_steps();
    row.alpha_eval = e.alpha;
    row.train_alpha = learner_->current_alpha();
    row.updates = updates();
    row.deterministic = e.deterministic;
    row.stochastic = e.stochastic;
    row.entropic_value = e.entropic_value;
    row.faults = env_->fault_count();
    rows.push_back(row);
  }
  return rows;
}

void Trainer::checkpoint_loaded() {
  // What a loaded file decides loops and indices with is checked before it is used.
  // Between two steps the credit of updates owed is in [0, 1).
  if (!(progress_.credit() >= 0.0 && progress_.credit() < 1.0))
    throw std::runtime_error(fmt::format(
        "checkpoint: the trainer's update credit {} is outside [0, 1)", progress_.credit()));
  if (env_steps() != progress_.batch_steps() * config_.num_agents)
    throw std::runtime_error(
        fmt::format("checkpoint: {} transitions do not make {} steps of {} agents", env_steps(),
                    progress_.batch_steps(), config_.num_agents));
  buffer_->check_loaded();
  if (value_) value_->check_loaded();
  env_->state_loaded();
}

std::vector<nn::Record> Trainer::checkpoint_records() {
  std::vector<nn::Record> records;
  learner_->append_records(records);
  buffer_->append_records(records, "replay");
  for (env::StateArray& a : env_->state())
    std::visit([&](auto span) { records.push_back({"env." + a.name, span}); }, a.data);
  auto whole = [](simd::MatView v) { return std::span<float>(v.data, v.rows * v.ld); };
  for (auto [name, view] : {std::pair{"env.out.obs", out_->obs},
                            {"env.out.final_obs", out_->final_obs},
                            {"env.out.reward", out_->reward},
                            {"env.out.terminated", out_->terminated},
                            {"env.out.truncated", out_->truncated},
                            {"env.out.episode_return", out_->episode_return},
                            {"env.out.episode_length", out_->episode_length}})
    records.push_back({name, whole(view)});
  if (projection()) {
    value_->append_records(records, "proj.value");
    AlphaDistribution& dist = learner_->alpha_distribution();
    records.push_back({"proj.probabilities", dist.probabilities_storage()});
    records.push_back({"proj.cdf", dist.cdf_storage()});
    records.push_back({"proj.agent_alpha", whole(agent_alpha_)});
    records.push_back({"proj.agent_return", whole(agent_return_)});
    records.push_back({"proj.agent_discount", whole(agent_discount_)});
  }
  progress_.append_records(records);
  return records;
}

}  // namespace mas
