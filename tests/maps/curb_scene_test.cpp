// Tests of maps/curb_scene.hpp: ray distances in the Embree scene equal the road geometry on
// straight roads and at junction corners, agree with a double-precision reference cast
// against the curb segments, cast16 equals cast lane by lane, casting from several threads
// changes nothing, and DenormalsZeroScope sets and restores the MXCSR.
#include "maps/curb_scene.hpp"

#include "tests/support/thread_counts.hpp"

#include <doctest/doctest.h>
#include <tbb/parallel_for.h>
#include <xmmintrin.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

using namespace mas::maps;

constexpr double kPi = std::numbers::pi;
constexpr std::array<Vec2, 4> kDir = {Vec2{1, 0}, Vec2{0, 1}, Vec2{-1, 0},
                                      Vec2{0, -1}};  // E, N, W, S
constexpr double kTol = 1e-4;                        // m

RoadMap town(const std::string& name) {
  return load_road_map(resolve_map(name));
}

double dist(Vec2 a, Vec2 b) {
  return std::hypot(a.x - b.x, a.y - b.y);
}
Vec2 add(Vec2 a, Vec2 b, double t = 1.0) {
  return {a.x + t * b.x, a.y + t * b.y};
}
Vec2 unit_between(Vec2 a, Vec2 b) {
  return {(b.x - a.x) / dist(a, b), (b.y - a.y) / dist(a, b)};
}

std::vector<std::array<bool, 4>> arms_of(const RoadMap& m) {
  std::vector<std::array<bool, 4>> arms(m.nodes.size(), {false, false, false, false});
  for (const auto& road : m.roads)
    for (int end = 0; end < 2; ++end) {
      const Vec2 u = unit_between(m.nodes[road[end]], m.nodes[road[1 - end]]);
      for (std::size_t d = 0; d < 4; ++d)
        if (u.x * kDir[d].x + u.y * kDir[d].y > 0.99) arms[road[end]][d] = true;
    }
  return arms;
}

// One ray as the scene sees it: float origin and unit direction.
struct Ray {
  float x, y, dx, dy;
};

Ray make_ray(Vec2 o, double angle) {
  return {static_cast<float>(o.x), static_cast<float>(o.y), static_cast<float>(std::cos(angle)),
          static_cast<float>(std::sin(angle))};
}
Ray make_ray(Vec2 o, Vec2 d) {
  const double n = std::hypot(d.x, d.y);
  return {static_cast<float>(o.x), static_cast<float>(o.y), static_cast<float>(d.x / n),
          static_cast<float>(d.y / n)};
}

float cast(const CurbScene& scene, const Ray& r, float range) {
  const DenormalsZeroScope ftz;
  return scene.cast(r.x, r.y, r.dx, r.dy, range);
}

// Reference: the first crossing of the ray with any segment, in double (range if none), and
// |cos| of the angle between the ray and that segment's normal.
struct Hit {
  double t, incidence;
};

Hit reference_cast(const std::vector<Segment>& curbs, const Ray& r, double range) {
  const double ox = r.x, oy = r.y, dx = r.dx, dy = r.dy;
  Hit best{range, 1.0};
  for (const Segment& s : curbs) {
    const double ex = s.b.x - s.a.x, ey = s.b.y - s.a.y;
    const double den = dx * ey - dy * ex;
    if (std::abs(den) < 1e-15) continue;  // parallel
    const double wx = s.a.x - ox, wy = s.a.y - oy;
    const double t = (wx * ey - wy * ex) / den, lambda = (wx * dy - wy * dx) / den;
    if (t >= 0.0 && lambda >= 0.0 && lambda <= 1.0 && t < best.t)
      best = {t, std::abs(den) / std::hypot(ex, ey)};
  }
  return best;
}

// The longest road of a map: its end nodes and direction.
std::size_t longest_road(const RoadMap& m) {
  std::size_t best = 0;
  for (std::size_t k = 1; k < m.roads.size(); ++k)
    if (dist(m.nodes[m.roads[k][0]], m.nodes[m.roads[k][1]]) >
        dist(m.nodes[m.roads[best][0]], m.nodes[m.roads[best][1]]))
      best = k;
  return best;
}

// A random point on the road: rejection sampling in the nodes' bounding box.
Vec2 random_on_road(const RoadMap& m, std::mt19937_64& rng) {
  double x0 = m.nodes[0].x, x1 = x0, y0 = m.nodes[0].y, y1 = y0;
  for (const Vec2& p : m.nodes)
    x0 = std::min(x0, p.x), x1 = std::max(x1, p.x), y0 = std::min(y0, p.y), y1 = std::max(y1, p.y);
  std::uniform_real_distribution<double> ux(x0 - 5.0, x1 + 5.0), uy(y0 - 5.0, y1 + 5.0);
  for (;;) {
    const Vec2 p{ux(rng), uy(rng)};
    if (on_road(m, p)) return p;
  }
}

}  // namespace

TEST_CASE("the scene holds one quad per curb segment and refuses an empty curb list") {
  const RoadMap m = town("town02");
  const auto curbs = curb_segments(m);
  const CurbScene scene(curbs);
  CHECK(scene.quads() == curbs.size());
  CHECK(scene.scene() != nullptr);
  CHECK_THROWS_AS(CurbScene(std::vector<Segment>{}), std::invalid_argument);
}

TEST_CASE("ray distances on a straight road equal the geometry") {
  const RoadMap m = town("town02");
  const CurbScene scene(curb_segments(m));
  const std::size_t k = longest_road(m);
  const double c = m.curb_offset, offset = m.lane_offset, s = m.junction_setback;
  const auto arms = arms_of(m);
  for (int end = 0; end < 2; ++end) {
    // the lane heading from node a to node b, at mid-road
    const std::size_t ia = m.roads[k][end], ib = m.roads[k][1 - end];
    const Vec2 a = m.nodes[ia], b = m.nodes[ib];
    const Vec2 u = unit_between(a, b), right{u.y, -u.x};
    const double half = 0.5 * dist(a, b);
    const Vec2 o = add(add(a, u, half), right, offset);
    CAPTURE(ia);
    CAPTURE(ib);

    // perpendicular to the right and the left: curb_offset - / + lane_offset
    CHECK(std::abs(cast(scene, make_ray(o, right), 50.0f) - (c - offset)) < kTol);
    CHECK(std::abs(cast(scene, make_ray(o, Vec2{-right.x, -right.y}), 50.0f) - (c + offset)) <
          kTol);
    // at theta from the perpendicular: d / cos(theta), forwards and backwards
    for (double theta : {-1.0, -0.6, -0.3, 0.2, 0.5, 1.0}) {
      CAPTURE(theta);
      const Vec2 to_right =
          add(Vec2{right.x * std::cos(theta), right.y * std::cos(theta)}, u, std::sin(theta));
      const Vec2 to_left =
          add(Vec2{-right.x * std::cos(theta), -right.y * std::cos(theta)}, u, std::sin(theta));
      REQUIRE((c + offset) * std::tan(std::abs(theta)) <
              half - s);  // the hit is on this road's curb
      CHECK(std::abs(cast(scene, make_ray(o, to_right), 50.0f) - (c - offset) / std::cos(theta)) <
            kTol);
      CHECK(std::abs(cast(scene, make_ray(o, to_left), 50.0f) - (c + offset) / std::cos(theta)) <
            kTol);
    }
    // along the road nothing is within range
    const float range = 20.0f;
    REQUIRE(half - s > range);
    CHECK(cast(scene, make_ray(o, u), range) == range);
    CHECK(cast(scene, make_ray(o, Vec2{-u.x, -u.y}), range) == range);
    // Where the road ends at a T with no arm straight on, the ray along the lane crosses the
    // junction and stops at the far curb: half the road plus curb_offset.
    std::size_t straight_on = 4;
    for (std::size_t d = 0; d < 4; ++d)
      if (kDir[d].x * u.x + kDir[d].y * u.y > 0.99) straight_on = d;
    REQUIRE(straight_on < 4);
    CHECK(arms[ib][(straight_on + 2) % 4]);  // the road itself, seen from b
    if (!arms[ib][straight_on]) {
      CHECK(std::abs(cast(scene, make_ray(o, u), 1000.0f) - (half + c)) < kTol);
    } else {
      MESSAGE("road " << k << " continues straight on at node " << ib);
    }
  }
}

TEST_CASE(
    "in a junction rays reach the missing arm's curb and the corner arcs where the circle says") {
  const RoadMap m = town("town02");
  const auto curbs = curb_segments(m);
  const CurbScene scene(curbs);
  const auto arms = arms_of(m);
  const double c = m.curb_offset, s = m.junction_setback, r = s - c;
  const double chord_error = r * (1.0 - std::cos(kPi / 16.0)) + kTol;  // 8 chords a quarter
  std::size_t t_junctions = 0, corners = 0;
  double worst_arc = 0.0;
  for (std::size_t k = 0; k < m.nodes.size(); ++k) {
    if (std::count(arms[k].begin(), arms[k].end(), true) != 3) continue;
    ++t_junctions;
    CAPTURE(k);
    const Vec2 node = m.nodes[k];
    for (std::size_t d = 0; d < 4; ++d) {
      if (!arms[k][d]) {
        CHECK(std::abs(cast(scene, make_ray(node, kDir[d]), 50.0f) - c) < kTol);
        continue;
      }
      const std::size_t e = (d + 1) % 4;
      if (!arms[k][e]) continue;
      ++corners;
      // Rays from the node between arms d and e; the arc is the circle of radius r about the
      // square's corner C = node + s (u + v), which lies at 45 degrees and s sqrt(2) away.
      const Vec2 u = kDir[d], v = kDir[e];
      const Vec2 centre = add(add(node, u, s), v, s);
      // (45 degrees, through the vertex between chords 4 and 5, has its own test below)
      for (double phi_deg : {40.0, 42.5, 44.0, 46.0, 47.5, 50.0}) {
        CAPTURE(phi_deg);
        const double phi = phi_deg * kPi / 180.0;
        const Vec2 w = add(Vec2{u.x * std::cos(phi), u.y * std::cos(phi)}, v, std::sin(phi));
        const Ray ray = make_ray(node, w);
        // ray-circle: |t w - (C - node)|^2 = r^2, nearer root
        const Vec2 to_c{centre.x - node.x, centre.y - node.y};
        const double b = w.x * to_c.x + w.y * to_c.y, q = to_c.x * to_c.x + to_c.y * to_c.y - r * r;
        REQUIRE(b * b - q > 0.0);
        const double t_circle = b - std::sqrt(b * b - q);
        const float got = cast(scene, ray, 50.0f);
        CHECK(std::abs(got - t_circle) < chord_error);
        worst_arc = std::max(worst_arc, std::abs(got - t_circle));
        // and exactly the polygon of chords
        CHECK(std::abs(got - reference_cast(curbs, ray, 50.0).t) < kTol);
      }
    }
  }
  CHECK(t_junctions == 8);  // maps/data/README.md: Town02 has 8 T-junctions
  CHECK(corners == 2 * t_junctions);
  MESSAGE("largest gap between the chords and the arc along a ray: " << worst_arc << " m (bound "
                                                                     << chord_error << ")");
}

// Adjacent curb quads would share their end edges exactly, where Embree's quad test is not
// watertight; CurbScene overlaps them so that a ray through a chord vertex still hits.
TEST_CASE("a ray through the vertex between two corner chords still hits the curb") {
  const RoadMap m = town("town02");
  const CurbScene scene(curb_segments(m));
  const auto arms = arms_of(m);
  const double s = m.junction_setback, r = s - m.curb_offset;
  const double want = s * std::sqrt(2.0) - r;  // the circle's nearest point on the diagonal
  std::size_t leaks = 0;
  for (std::size_t k = 0; k < m.nodes.size(); ++k)
    for (std::size_t d = 0; d < 4; ++d) {
      if (!arms[k][d] || !arms[k][(d + 1) % 4]) continue;
      CAPTURE(k);
      CAPTURE(d);
      const Vec2 diag = add(kDir[d], kDir[(d + 1) % 4]);
      // and a fan of rays a few ulps either side of the exact diagonal
      for (int i = -8; i <= 8; ++i) {
        const double a = std::atan2(diag.y, diag.x) + i * 2e-7;
        const float got = cast(scene, make_ray(m.nodes[k], a), 50.0f);
        if (got > 10.0f)
          ++leaks;
        else
          CHECK(std::abs(got - want) < 1e-4);
      }
    }
  CHECK_MESSAGE(leaks == 0, leaks << " rays aimed near a chord vertex passed through the curb");
}

TEST_CASE("cast agrees with a double-precision reference cast against the curb segments") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const RoadMap m = town(name);
    const auto curbs = curb_segments(m);
    const CurbScene scene(curbs);
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> angle(-kPi, kPi);
    std::size_t hits = 0;
    double worst = 0.0;
    for (int i = 0; i < 2000; ++i) {
      const Ray ray = make_ray(random_on_road(m, rng), angle(rng));
      const float range = 60.0f;
      const Hit want = reference_cast(curbs, ray, range);
      const float got = cast(scene, ray, range);
      CAPTURE(ray.x);
      CAPTURE(ray.y);
      CAPTURE(ray.dx);
      CAPTURE(ray.dy);
      CAPTURE(want.incidence);
      // Float vertices and arithmetic put the hit within 1e-4 m of the curb across it; along
      // a ray that grazes the curb that is 1e-4 / cos(incidence).
      CHECK(std::abs(got - want.t) * want.incidence < kTol);
      CHECK(got >= 0.0f);
      CHECK(got <= range);
      if (want.t < range) {
        ++hits;
        worst = std::max(worst, std::abs(got - want.t) * want.incidence);
      } else {
        CHECK(got == range);
      }
    }
    CHECK(hits > 1000);  // most rays from the road meet a curb within 60 m
    MESSAGE(name << ": " << hits << " of 2000 rays hit; largest error across the curb " << worst
                 << " m");
  }
}

TEST_CASE("cast16 equals cast for every active lane and leaves inactive lanes untouched") {
  const RoadMap m = town("town01");
  const CurbScene scene(curb_segments(m));
  std::mt19937_64 rng(99);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::size_t compared = 0, bitwise = 0;
  float worst = 0.0f;
  const float range = 40.0f, sentinel = -7.5f;
  // full packets, then masks with 0, 1, 7, 15 active lanes, a checkerboard and a random mask
  for (int packet = 0; packet < 64; ++packet) {
    alignas(64) int valid[16];
    alignas(64) float x[16], y[16], dx[16], dy[16], got[16];
    const int pattern = packet % 8;
    for (int k = 0; k < 16; ++k) {
      const Ray ray = make_ray(random_on_road(m, rng), angle(rng));
      x[k] = ray.x, y[k] = ray.y, dx[k] = ray.dx, dy[k] = ray.dy;
      got[k] = sentinel;
      bool on = true;
      switch (pattern) {
        case 0:
        case 1:
          on = true;
          break;
        case 2:
          on = false;
          break;
        case 3:
          on = k < 1;
          break;
        case 4:
          on = k < 7;
          break;
        case 5:
          on = k < 15;
          break;
        case 6:
          on = k % 2 == 1;
          break;
        default:
          on = ((rng() >> 17) & 1u) != 0;
          break;
      }
      valid[k] = on ? -1 : 0;
    }
    {
      const DenormalsZeroScope ftz;
      scene.cast16(valid, x, y, dx, dy, range, got);
    }
    for (int k = 0; k < 16; ++k) {
      CAPTURE(packet);
      CAPTURE(k);
      if (valid[k] == 0) {
        CHECK(got[k] == sentinel);
        continue;
      }
      const float one = cast(scene, Ray{x[k], y[k], dx[k], dy[k]}, range);
      CHECK(std::abs(got[k] - one) < 1e-5f);
      ++compared;
      bitwise += std::memcmp(&got[k], &one, sizeof(float)) == 0 ? 1 : 0;
      worst = std::max(worst, std::abs(got[k] - one));
    }
  }
  CHECK(compared > 300);
  MESSAGE("cast16 vs cast over " << compared << " active rays: " << bitwise << " bitwise equal"
                                 << std::string(bitwise == compared ? " (all)" : "")
                                 << ", largest difference " << worst << " m");
}

TEST_CASE("a ray from a non-finite origin or along a non-finite direction is not cast: NaN") {
  // Embree asserts on such rays (found by fuzz_checkpoint through a car state gone NaN).
  const CurbScene scene(curb_segments(town("town02")));
  const DenormalsZeroScope denormals;
  const float nan = std::nanf(""), inf = INFINITY;
  CHECK(std::isnan(scene.cast(nan, 0.0f, 1.0f, 0.0f, 20.0f)));
  CHECK(std::isnan(scene.cast(0.0f, 0.0f, inf, 0.0f, 20.0f)));
  CHECK(std::isnan(scene.cast(1e30f, 0.0f, 1.0f, 0.0f, 20.0f)));
  alignas(64) int valid[16];
  alignas(64) float x[16], y[16], dx[16], dy[16], got[16], alone[16];
  for (int k = 0; k < 16; ++k) {
    valid[k] = -1;
    x[k] = 10.0f * float(k);
    y[k] = 5.0f;
    dx[k] = 1.0f;
    dy[k] = 0.0f;
  }
  x[3] = nan;
  dy[7] = -inf;
  scene.cast16(valid, x, y, dx, dy, 20.0f, got);
  for (int k = 0; k < 16; ++k) {
    CAPTURE(k);
    if (k == 3 || k == 7) {
      CHECK(std::isnan(got[k]));
    } else {
      alone[k] = scene.cast(x[k], y[k], dx[k], dy[k], 20.0f);
      CHECK(got[k] == doctest::Approx(alone[k]).epsilon(1e-5));
    }
  }
}

TEST_CASE("casting from several threads gives the same distances as one thread") {
  const RoadMap m = town("town01");
  const CurbScene scene(curb_segments(m));
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> angle(-kPi, kPi);
  std::vector<Ray> rays;
  for (int i = 0; i < 4096; ++i)
    rays.push_back(make_ray(random_on_road(m, rng), angle(rng)));
  std::vector<float> serial(rays.size());
  for (std::size_t i = 0; i < rays.size(); ++i)
    serial[i] = cast(scene, rays[i], 50.0f);
  for (int threads : {1, 2}) {
    CAPTURE(threads);
    std::vector<float> parallel(rays.size(), -1.0f);
    mas::test::with_threads(threads, [&] {
      tbb::parallel_for(std::size_t{0}, rays.size() / 16, [&](std::size_t p) {
        const DenormalsZeroScope ftz;
        alignas(64) int valid[16];
        alignas(64) float x[16], y[16], dx[16], dy[16];
        for (std::size_t k = 0; k < 16; ++k) {
          const Ray& r = rays[16 * p + k];
          valid[k] = -1, x[k] = r.x, y[k] = r.y, dx[k] = r.dx, dy[k] = r.dy;
        }
        scene.cast16(valid, x, y, dx, dy, 50.0f, &parallel[16 * p]);
        // and the single-ray path from a worker thread
        parallel[16 * p] = scene.cast(x[0], y[0], dx[0], dy[0], 50.0f);
      });
    });
    for (std::size_t i = 0; i < rays.size(); ++i) {
      CAPTURE(i);
      if (i % 16 == 0) {
        CHECK(parallel[i] == serial[i]);
      } else {
        CHECK(std::abs(parallel[i] - serial[i]) < 1e-5f);
      }
    }
  }
}

TEST_CASE("DenormalsZeroScope sets FTZ and DAZ and restores the previous MXCSR after the scope") {
  constexpr unsigned int kFtzDaz = 0x8040u;
  const unsigned int original = _mm_getcsr();
  volatile float tiny = 1e-39f;  // a denormal
  volatile float one = 1.0f;
  for (const unsigned int start : {original & ~kFtzDaz, original | 0x8000u, original | kFtzDaz}) {
    CAPTURE(start);
    _mm_setcsr(start);
    const unsigned int before = _mm_getcsr();
    {
      const DenormalsZeroScope ftz;
      const unsigned int inside = _mm_getcsr();
      CHECK((inside & kFtzDaz) == kFtzDaz);
      CHECK((inside & ~kFtzDaz) == (before & ~kFtzDaz));  // nothing else changes
      CHECK(tiny * one == 0.0f);                          // denormals read as zero
      {
        const DenormalsZeroScope nested;
        CHECK((_mm_getcsr() & kFtzDaz) == kFtzDaz);
      }
      CHECK(_mm_getcsr() == inside);  // the nested scope restores the outer one's state
    }
    CHECK(_mm_getcsr() == before);
  }
  _mm_setcsr(original & ~kFtzDaz);
  CHECK(tiny * one != 0.0f);  // IEEE denormals again outside the scope
  _mm_setcsr(original);
}
