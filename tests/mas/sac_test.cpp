#include "mas/sac.hpp"

#include "mas/rng_purpose.hpp"
#include "nn/reference.hpp"
#include "simd/random.hpp"
#include "tests/support/files.hpp"
#include "tests/support/finite_difference.hpp"
#include "tests/support/mlp_grads.hpp"

#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <utility>
#include <vector>

using namespace mas;
using Mat = nn::ref::Matrix<double>;
using Vec = nn::ref::Vector<double>;

namespace {

constexpr uint64_t kSeed = 42;
constexpr uint32_t kUpdate = 7;

SacConfig small_config(AlphaMode mode) {
  SacConfig c;
  c.obs_dim = 3;
  c.act_dim = 2;
  c.hidden = {16, 9};
  c.batch = 17;
  c.mode = mode;
  if (mode == AlphaMode::kSampled) {
    c.alpha = {AlphaKind::kUniform, 0.0f, 2.0f};
    c.alpha_per_sample = true;
  } else {
    c.alpha = {AlphaKind::kFixed, 0.3f};
  }
  return c;
}

// A minibatch of random transitions; samples 0, 3, 6, ... are terminal.
void fill_minibatch(Minibatch& mb) {
  simd::fill_normal(simd::Rng{5}, {1, 0}, mb.obs);
  simd::fill_uniform(simd::Rng{5}, {2, 0}, mb.action);
  simd::fill_normal(simd::Rng{5}, {3, 0}, mb.reward);
  simd::fill_normal(simd::Rng{5}, {4, 0}, mb.next_obs);
  for (std::size_t j = 0; j < mb.batch; ++j) {
    mb.action(0, j) = 2 * mb.action(0, j) - 1;
    mb.action(1, j) = 2 * mb.action(1, j) - 1;
    mb.terminated(0, j) = j % 3 == 0 ? 1.0f : 0.0f;
  }
}

// [rows of a; rows of b; alpha feature] as a double matrix, sample j in column j.
Mat stack(const SacConfig& c, const Mat& a, const Mat& b, std::span<const float> alpha) {
  const Eigen::Index n = a.cols();
  const Eigen::Index feat = c.conditioned() ? 1 : 0;
  Mat x(a.rows() + b.rows() + feat, n);
  x.topRows(a.rows()) = a;
  if (b.rows()) x.middleRows(a.rows(), b.rows()) = b;
  if (feat)
    for (Eigen::Index j = 0; j < n; ++j)
      x(x.rows() - 1, j) = c.conditioning.feature(alpha[j]);
  return x;
}

// The policy's action and log-probability for every column of obs, with noise eps.
struct PolicyOut {
  Mat action;
  Vec log_prob;
};
PolicyOut policy(nn::ref::EigenMlp<double>& actor, const SacConfig& c, const Mat& x,
                 const Mat& eps) {
  const Mat head = actor.forward(x);
  PolicyOut out{Mat(c.act_dim, x.cols()), Vec(x.cols())};
  for (Eigen::Index j = 0; j < x.cols(); ++j) {
    const auto s = nn::ref::squashed_gaussian<double>(head.col(j), eps.col(j), c.log_std);
    out.action.col(j) = s.action;
    out.log_prob(j) = s.log_prob;
  }
  return out;
}

Mat noise(Purpose p, std::size_t act, std::size_t n) {
  simd::Arena arena;
  simd::MatView e = arena.alloc<float>(act, n);
  simd::fill_normal(simd::Rng{kSeed}, {purpose(p), kUpdate}, e);
  return nn::ref::to_matrix<double>(e, n);
}

double scaled_error(const Mat& a, const Mat& b) {
  return (a - b).cwiseAbs().maxCoeff() / std::max(1e-3, b.cwiseAbs().maxCoeff());
}

}  // namespace

TEST_CASE(
    "the critic target and loss equal a direct computation, bootstrapping only through "
    "truncation") {
  for (AlphaMode mode : {AlphaMode::kFixed, AlphaMode::kSampled}) {
    CAPTURE(static_cast<int>(mode));
    const SacConfig c = small_config(mode);
    SacLearner learner(c, kSeed, 32);
    // Targets that differ from the critic, as after some training.
    for (float& p : learner.target().params())
      p *= 1.1f;
    Minibatch mb(c.obs_dim, c.act_dim, c.batch);
    fill_minibatch(mb);
    learner.begin_minibatch(mb, kUpdate);
    const double loss = learner.critic_stage(StageStep::kGradientsOnly);

    const std::size_t n = c.batch;
    const auto alpha = learner.alpha();
    const Mat s = nn::ref::to_matrix<double>(mb.obs, n),
              a = nn::ref::to_matrix<double>(mb.action, n);
    const Mat s2 = nn::ref::to_matrix<double>(mb.next_obs, n);
    nn::ref::EigenMlp<double> actor(learner.actor());
    const PolicyOut next = policy(actor, c, stack(c, s2, Mat(0, n), alpha),
                                  noise(Purpose::kTargetNoise, c.act_dim, n));
    Vec y(n);
    for (int k = 0; k < 2; ++k) {
      nn::ref::EigenMlp<double> target(learner.target(), k);
      const Mat qk = target.forward(stack(c, s2, next.action, alpha));
      for (std::size_t j = 0; j < n; ++j)
        y(j) = k == 0 ? qk(0, j) : std::min(y(j), qk(0, j));
    }
    for (std::size_t j = 0; j < n; ++j) {
      const double soft = y(j) - alpha[j] * next.log_prob(j);
      y(j) = mb.reward(0, j) + (mb.terminated(0, j) != 0 ? 0.0 : c.gamma * soft);
      if (mb.terminated(0, j) != 0) REQUIRE(learner.critic_targets()(0, j) == mb.reward(0, j));
      REQUIRE(learner.critic_targets()(0, j) == doctest::Approx(y(j)).epsilon(1e-5).scale(1.0));
    }

    double loss_ref = 0;
    for (std::size_t k = 0; k < 2; ++k) {
      nn::ref::EigenMlp<double> critic(learner.critic(), k);
      const Mat q = critic.forward(stack(c, s, a, alpha));
      const Mat err = q - y.transpose();
      loss_ref += 0.5 * err.squaredNorm() / double(n);
      critic.backward(err / double(n));
      for (std::size_t l = 0; l < critic.w.size(); ++l)
        CHECK(scaled_error(test::weight_grad(learner.critic(), l, k), critic.dw[l]) < 1e-4);
    }
    CHECK(loss == doctest::Approx(loss_ref).epsilon(1e-5));
  }
}

TEST_CASE("the actor gradient equals finite differences of the actor loss") {
  for (AlphaMode mode : {AlphaMode::kFixed, AlphaMode::kSampled}) {
    CAPTURE(static_cast<int>(mode));
    const SacConfig c = small_config(mode);
    SacLearner learner(c, kSeed, 32);
    Minibatch mb(c.obs_dim, c.act_dim, c.batch);
    fill_minibatch(mb);
    learner.begin_minibatch(mb, kUpdate);
    const double loss = learner.actor_stage(StageStep::kGradientsOnly);

    const std::size_t n = c.batch;
    const auto alpha = learner.alpha();
    const Mat x = stack(c, nn::ref::to_matrix<double>(mb.obs, n), Mat(0, n), alpha);
    const Mat eps = noise(Purpose::kActorNoise, c.act_dim, n);
    const Mat s = nn::ref::to_matrix<double>(mb.obs, n);
    nn::ref::EigenMlp<double> actor(learner.actor());
    nn::ref::EigenMlp<double> q1(learner.critic(), 0), q2(learner.critic(), 1);
    auto actor_loss = [&] {
      const PolicyOut pi = policy(actor, c, x, eps);
      const Mat xq = stack(c, s, pi.action, alpha);
      const Mat v1 = q1.forward(xq), v2 = q2.forward(xq);
      double l = 0;
      for (std::size_t j = 0; j < n; ++j)
        l += alpha[j] * pi.log_prob(j) - std::min(v1(0, j), v2(0, j));
      return l / double(n);
    };
    CHECK(loss == doctest::Approx(actor_loss()).epsilon(1e-5));
    const double h = 1e-6;
    double worst = 0;
    for (std::size_t l = 0; l < actor.w.size(); ++l) {
      const Mat g = test::weight_grad(learner.actor(), l, 0);
      for (Eigen::Index i = 0; i < actor.w[l].size(); ++i)
        worst = std::max(worst,
                         std::fabs(g(i) - test::central_difference(actor.w[l](i), h, actor_loss)));
    }
    CHECK(worst < 2e-4);
  }
}

TEST_CASE("SACV1 lowers alpha while the policy's entropy is above target, and raises it below") {
  SacConfig c = small_config(AlphaMode::kLearned);
  for (float offset : {-20.0f, 20.0f}) {
    c.target_entropy_offset = offset;  // a target far below (above) any entropy reached here
    SacLearner learner(c, kSeed, 32);
    Minibatch mb(c.obs_dim, c.act_dim, c.batch);
    fill_minibatch(mb);
    const float before = learner.current_alpha();
    for (uint32_t u = 0; u < 5; ++u) {
      learner.begin_minibatch(mb, u);
      learner.critic_stage(StageStep::kApply);
      learner.actor_stage(StageStep::kApply);
      learner.alpha_stage(StageStep::kApply);
    }
    CAPTURE(offset);
    if (offset < 0) CHECK(learner.current_alpha() < before);
    if (offset > 0) CHECK(learner.current_alpha() > before);
    CHECK(learner.current_alpha() ==
          doctest::Approx(before * std::exp((offset < 0 ? -5 : 5) * c.alpha_lr)).epsilon(1e-3));
  }
}

TEST_CASE("MAS draws one alpha per minibatch by default and conditions every network on it") {
  SacConfig c = small_config(AlphaMode::kSampled);
  c.alpha_per_sample = false;
  SacLearner learner(c, kSeed, 32);
  CHECK(learner.actor().in_dim() == c.obs_dim + 1);
  CHECK(learner.critic().in_dim() == c.obs_dim + c.act_dim + 1);
  Minibatch mb(c.obs_dim, c.act_dim, c.batch);
  fill_minibatch(mb);
  learner.begin_minibatch(mb, 3);
  const auto a = learner.alpha();
  for (float x : a)
    CHECK(x == a[0]);
  CHECK(a[0] >= 0.0f);
  CHECK(a[0] < 2.0f);
  const float first = a[0];
  learner.begin_minibatch(mb, 4);
  CHECK(learner.alpha()[0] != first);

  SacLearner plain(small_config(AlphaMode::kFixed), kSeed, 32);
  CHECK(plain.actor().in_dim() == c.obs_dim);
  CHECK(plain.critic().in_dim() == c.obs_dim + c.act_dim);
}

TEST_CASE("in bf16, a learner's stages see every write of its networks from outside") {
  if (!nn::bf16_available()) {
    MESSAGE("this CPU or build has no AVX512_BF16: skipped");
    return;
  }
  SacConfig c = small_config(AlphaMode::kSampled);
  c.precision = nn::Precision::kBf16;
  Minibatch mb(c.obs_dim, c.act_dim, c.batch);
  fill_minibatch(mb);
  // Learners of one seed that step every network (Adam and Polyak rewrite the bf16 copies as
  // they go), then take other parameters (another seed's initial ones) through the accessors
  // or through their checkpoint records: their next stages must compute what a learner given
  // the same parameters before its first stage computes, bit for bit.
  auto trained = [&] {
    auto l = std::make_unique<SacLearner>(c, kSeed, 32);
    for (uint32_t u = 0; u < 3; ++u) {
      l->begin_minibatch(mb, u);
      l->critic_stage(StageStep::kApply);
      l->actor_stage(StageStep::kApply);
      l->target_stage();
    }
    return l;
  };
  SacLearner source(c, kSeed + 1, 32);
  auto take = [](const nn::Mlp& from, nn::Mlp& to) {
    std::copy(from.params().begin(), from.params().end(), to.params().begin());
  };
  auto take_all = [&](SacLearner& to) {
    take(std::as_const(source).actor(), to.actor());
    take(std::as_const(source).critic(), to.critic());
    take(std::as_const(source).target(), to.target());
  };
  const auto by_accessors = trained(), by_records = trained();
  auto differs = [](const nn::Mlp& a, const nn::Mlp& b) {
    return !std::equal(a.params().begin(), a.params().end(), b.params().begin());
  };
  const SacLearner& before = *by_accessors;
  REQUIRE(differs(before.actor(), std::as_const(source).actor()));
  REQUIRE(differs(before.critic(), std::as_const(source).critic()));
  REQUIRE(differs(before.target(), std::as_const(source).target()));
  take_all(*by_accessors);
  test::TempDir dir("mas_sac_packs");
  std::vector<nn::Record> saved, loaded;
  source.append_records(saved);
  nn::save_records(dir.path / "source.bin", saved);
  by_records->append_records(loaded);
  nn::load_records(dir.path / "source.bin", loaded);
  SacLearner fresh(c, kSeed, 32);
  take_all(fresh);
  for (SacLearner* l : {by_accessors.get(), by_records.get(), &fresh}) {
    l->begin_minibatch(mb, kUpdate);
    l->critic_stage(StageStep::kGradientsOnly);
    l->actor_stage(StageStep::kGradientsOnly);
  }
  auto same_grads = [](const nn::Mlp& a, const nn::Mlp& b) {
    return std::equal(a.grads().begin(), a.grads().end(), b.grads().begin());
  };
  for (const SacLearner* l : {by_accessors.get(), by_records.get()}) {
    CAPTURE(l == by_records.get());
    for (std::size_t j = 0; j < c.batch; ++j)
      CHECK(l->critic_targets()(0, j) == fresh.critic_targets()(0, j));
    CHECK(same_grads(l->critic(), std::as_const(fresh).critic()));
    CHECK(same_grads(l->actor(), std::as_const(fresh).actor()));
  }
}

TEST_CASE("a learner's policy loads through the learner's records only") {
  SacLearner learner(small_config(AlphaMode::kFixed), kSeed, 32);
  std::vector<nn::Record> records;
  CHECK_THROWS_WITH_AS(learner.policy().append_records(records),
                       doctest::Contains("learner's records"), std::logic_error);
}

TEST_CASE("a learner rejects inconsistent settings, naming them") {
  SacConfig c = small_config(AlphaMode::kFixed);
  c.gamma = 1.5f;
  CHECK_THROWS_WITH_AS(SacLearner(c, 1, 16), doctest::Contains("gamma"), std::invalid_argument);
  c = small_config(AlphaMode::kLearned);
  c.alpha = {AlphaKind::kUniform, 0.0f, 1.0f};
  CHECK_THROWS_WITH_AS(SacLearner(c, 1, 16), doctest::Contains("Unif([0, 1])"),
                       std::invalid_argument);
}

TEST_CASE("every algorithm key maps to its mode and back; an unknown key is named with the known") {
  for (const AlgoName& a : kAlgoNames) {
    CHECK(algo_from_key(a.key) == a.mode);
    CHECK(std::string_view(algo_name(a.mode).key) == a.key);
  }
  CHECK_THROWS_WITH_AS(algo_from_key("sac"), "unknown algorithm 'sac' (known: sacv0, sacv1, mas)",
                       std::invalid_argument);
}

TEST_CASE("the thread choice keeps the way its probe timed faster, and probes again later") {
  using Way = ThreadChoice::Way;
  constexpr uint32_t probe_updates = ThreadChoice::kProbe, settle = ThreadChoice::kSettle;
  ThreadChoice choice;
  // A probe runs all threads, then one thread, and compares the medians of the updates after
  // each way's first `settle`: those may be as slow as they like, and one very fast update
  // does not decide it either.
  auto probe = [&](double all_seconds, double one_seconds) {
    for (uint32_t i = 0; i < 2 * probe_updates; ++i) {
      const Way way = choice.next();
      REQUIRE(way == (i < probe_updates ? Way::kAllThreads : Way::kOneThread));
      const uint32_t position = i % probe_updates;
      double seconds = way == Way::kAllThreads ? all_seconds : one_seconds;
      if (position < settle) seconds = 100.0;
      if (way == Way::kAllThreads && position == settle) seconds = 0.01;
      choice.record(way, seconds);
    }
  };
  CHECK(choice.chosen() == Way::kAllThreads);
  probe(2.0, 1.0);
  CHECK(choice.chosen() == Way::kOneThread);
  // Until the next probe every update runs the chosen way, however long it takes.
  for (uint32_t i = 2 * probe_updates; i < ThreadChoice::kPeriod; ++i) {
    REQUIRE(choice.next() == Way::kOneThread);
    choice.record(Way::kOneThread, 9.0);
  }
  probe(1.0, 3.0);
  CHECK(choice.chosen() == Way::kAllThreads);
  CHECK(choice.next() == Way::kAllThreads);
}
