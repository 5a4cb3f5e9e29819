// Tests of maps/road_geometry.hpp: on_road follows the strips, junction squares, missing arms
// and corner arcs of the format's geometry; the curb segments are exactly the boundary of that
// region; the RoadMask raster agrees with on_road away from the curbs.
#include "maps/road_geometry.hpp"

#include "maps/lane_graph.hpp"

#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

using namespace mas::maps;

constexpr double kPi = std::numbers::pi;
// The four arm directions of a node, counter-clockwise: E, N, W, S.
constexpr std::array<Vec2, 4> kDir = {Vec2{1, 0}, Vec2{0, 1}, Vec2{-1, 0}, Vec2{0, -1}};

RoadMap town(const std::string& name) {
  return load_road_map(resolve_map(name));
}

Vec2 add(Vec2 a, Vec2 b, double t = 1.0) {
  return {a.x + t * b.x, a.y + t * b.y};
}
double dist(Vec2 a, Vec2 b) {
  return std::hypot(a.x - b.x, a.y - b.y);
}

double distance_to_segment(Vec2 p, const Segment& s) {
  const Vec2 d{s.b.x - s.a.x, s.b.y - s.a.y};
  const double len2 = d.x * d.x + d.y * d.y;
  const double t =
      len2 > 0 ? std::clamp(((p.x - s.a.x) * d.x + (p.y - s.a.y) * d.y) / len2, 0.0, 1.0) : 0.0;
  return dist(p, add(s.a, d, t));
}

double distance_to_curbs(Vec2 p, const std::vector<Segment>& curbs) {
  double best = std::numeric_limits<double>::infinity();
  for (const Segment& s : curbs)
    best = std::min(best, distance_to_segment(p, s));
  return best;
}

// arms[node][d]: a road leaves the node in direction kDir[d], from the map's data.
std::vector<std::array<bool, 4>> arms_of(const RoadMap& m) {
  std::vector<std::array<bool, 4>> arms(m.nodes.size(), {false, false, false, false});
  for (const auto& road : m.roads) {
    for (int end = 0; end < 2; ++end) {
      const Vec2 from = m.nodes[road[end]], to = m.nodes[road[1 - end]];
      const Vec2 u{(to.x - from.x) / dist(from, to), (to.y - from.y) / dist(from, to)};
      for (std::size_t d = 0; d < 4; ++d)
        if (u.x * kDir[d].x + u.y * kDir[d].y > 0.99) arms[road[end]][d] = true;
    }
  }
  return arms;
}

struct Box {
  double x0, y0, x1, y1;
};

Box bounds(const RoadMap& m, double pad) {
  Box b{m.nodes[0].x, m.nodes[0].y, m.nodes[0].x, m.nodes[0].y};
  for (const Vec2& p : m.nodes) {
    b.x0 = std::min(b.x0, p.x), b.x1 = std::max(b.x1, p.x);
    b.y0 = std::min(b.y0, p.y), b.y1 = std::max(b.y1, p.y);
  }
  return {b.x0 - pad, b.y0 - pad, b.x1 + pad, b.y1 + pad};
}

// The sagitta of one chord when a quarter circle of radius r is cut into n chords.
double sagitta(double r, int n) {
  return r * (1.0 - std::cos(0.25 * kPi / n));
}

}  // namespace

TEST_CASE("every lane centre and every turn path of both towns is on the road") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const LaneGraph g(town(name));
    std::vector<const Piece*> pieces;
    for (const Lane& l : g.lanes())
      pieces.push_back(&l.piece);
    for (const Movement& mv : g.movements())
      pieces.push_back(&mv.piece);
    for (const Piece* p : pieces)
      for (int k = 0; k <= 16; ++k) {
        const Vec2 q = p->point(p->length * k / 16.0);
        CAPTURE(q.x);
        CAPTURE(q.y);
        CHECK(on_road(g.map(), q));
      }
  }
}

TEST_CASE("mid-road, the road reaches curb_offset either side of the centreline and no further") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const RoadMap m = town(name);
    for (const auto& road : m.roads) {
      const Vec2 a = m.nodes[road[0]], b = m.nodes[road[1]];
      const Vec2 mid{0.5 * (a.x + b.x), 0.5 * (a.y + b.y)};
      const Vec2 n{-(b.y - a.y) / dist(a, b), (b.x - a.x) / dist(a, b)};
      for (double side : {-1.0, 1.0}) {
        CHECK(on_road(m, add(mid, n, side * (m.curb_offset - 0.01))));
        CHECK_FALSE(on_road(m, add(mid, n, side * (m.curb_offset + 0.01))));
      }
      CHECK(on_road(m, mid));
      // along the road the strip is on from node to node
      for (double t : {0.01, 0.25, 0.75, 0.99})
        CHECK(on_road(m, add(a, Vec2{b.x - a.x, b.y - a.y}, t)));
    }
  }
}

TEST_CASE("at every junction the missing arms end at curb_offset and the corners are rounded off") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const RoadMap m = town(name);
    const auto arms = arms_of(m);
    const double s = m.junction_setback, c = m.curb_offset, r = s - c;
    std::size_t t_junctions = 0;
    for (std::size_t k = 0; k < m.nodes.size(); ++k) {
      CAPTURE(k);
      const Vec2 node = m.nodes[k];
      const int present = std::count(arms[k].begin(), arms[k].end(), true);
      t_junctions += present == 3 ? 1 : 0;
      CHECK(on_road(m, node));
      for (std::size_t d = 0; d < 4; ++d) {
        const Vec2 u = kDir[d];
        if (!arms[k][d]) {
          // beyond a missing arm: on just inside the curb, off just beyond and further out
          CHECK(on_road(m, add(node, u, c - 0.01)));
          CHECK_FALSE(on_road(m, add(node, u, c + 0.01)));
          CHECK_FALSE(on_road(m, add(node, u, s)));
          continue;
        }
        const Vec2 v = kDir[(d + 1) % 4];
        if (!arms[k][(d + 1) % 4]) continue;
        // The corner between arms u and v: a disc of radius s - c centred on the square's
        // corner node + s (u + v). Along the diagonal node + t (u + v) the curb is at
        // t = s - r / sqrt(2).
        const Vec2 diag{u.x + v.x, u.y + v.y};
        const double t_arc = s - r / std::sqrt(2.0);
        CHECK(t_arc > c);  // the arc lies beyond both straight curbs
        CHECK(on_road(m, add(node, diag, t_arc - 0.01)));
        CHECK_FALSE(on_road(m, add(node, diag, t_arc + 0.01)));
        CHECK_FALSE(on_road(m, add(node, diag, s)));  // the disc's centre
        CHECK_FALSE(on_road(m, add(node, diag, s + 1.0)));
        // next to the arc's ends, just inside the straight curbs: on the road
        CHECK(on_road(m, add(add(node, u, s - 0.1), v, c - 0.01)));
        CHECK(on_road(m, add(add(node, v, s - 0.1), u, c - 0.01)));
        // a point of the disc beyond both curbs: off
        CHECK_FALSE(on_road(m, add(add(node, u, s - 0.5), v, c + 0.5)));
      }
    }
    CHECK(t_junctions == (name == "town01" ? 12u : 8u));  // maps/data/README.md
  }
}

TEST_CASE("curb_segments has two curbs per road, one per missing arm and arc_chords per corner") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const RoadMap m = town(name);
    const auto arms = arms_of(m);
    std::size_t missing = 0, corners = 0;
    for (const auto& a : arms)
      for (std::size_t d = 0; d < 4; ++d) {
        missing += a[d] ? 0 : 1;
        corners += a[d] && a[(d + 1) % 4] ? 1 : 0;
      }
    for (int chords : {1, 8, 13}) {
      CAPTURE(chords);
      CHECK(curb_segments(m, chords).size() == 2 * m.roads.size() + missing + chords * corners);
    }
    CHECK(curb_segments(m).size() == 2 * m.roads.size() + missing + 8 * corners);
    CHECK_THROWS_AS(curb_segments(m, 0), std::invalid_argument);
  }
}

TEST_CASE("the curbs are closed loops: every segment end meets exactly one other segment") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const RoadMap m = town(name);
    const auto curbs = curb_segments(m);
    std::vector<Vec2> ends;
    for (const Segment& s : curbs) {
      CHECK(dist(s.a, s.b) > 1e-3);
      ends.push_back(s.a);
      ends.push_back(s.b);
    }
    for (std::size_t i = 0; i < ends.size(); ++i) {
      std::size_t same = 0;
      for (std::size_t j = 0; j < ends.size(); ++j)
        same += j != i && dist(ends[i], ends[j]) < 1e-9 ? 1 : 0;
      CHECK(same == 1);
    }
  }
}

TEST_CASE("the corner chords' ends lie on the arc of radius setback - curb_offset") {
  const RoadMap m = town("town02");
  const auto arms = arms_of(m);
  const double s = m.junction_setback, r = s - m.curb_offset;
  const auto curbs = curb_segments(m);
  std::size_t on_arcs = 0;
  for (std::size_t k = 0; k < m.nodes.size(); ++k)
    for (std::size_t d = 0; d < 4; ++d) {
      if (!arms[k][d] || !arms[k][(d + 1) % 4]) continue;
      const Vec2 centre = add(add(m.nodes[k], kDir[d], s), kDir[(d + 1) % 4], s);
      for (const Segment& seg : curbs)
        if (std::abs(dist(seg.a, centre) - r) < 1e-9 && std::abs(dist(seg.b, centre) - r) < 1e-9) {
          ++on_arcs;
          // a chord of a quarter circle cut into 8: its length is 2 r sin(pi / 32)
          CHECK(dist(seg.a, seg.b) == doctest::Approx(2.0 * r * std::sin(kPi / 32)));
        }
    }
  std::size_t corners = 0;
  for (const auto& a : arms)
    for (std::size_t d = 0; d < 4; ++d)
      corners += a[d] && a[(d + 1) % 4] ? 1 : 0;
  CHECK(on_arcs == 8 * corners);
}

TEST_CASE("every curb segment is on the boundary: on the road to one side, off it to the other") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const RoadMap m = town(name);
    // 64 chords a quarter keep the chords within 2e-4 m of the arcs, well inside the 0.02 m probe.
    constexpr int kChords = 64;
    REQUIRE(sagitta(m.junction_setback - m.curb_offset, kChords) < 1e-3);
    for (const Segment& seg : curb_segments(m, kChords)) {
      const double len = dist(seg.a, seg.b);
      const Vec2 n{-(seg.b.y - seg.a.y) / len, (seg.b.x - seg.a.x) / len};
      for (double t : {0.05, 0.3, 0.5, 0.7, 0.95}) {
        const Vec2 p = add(seg.a, Vec2{seg.b.x - seg.a.x, seg.b.y - seg.a.y}, t);
        CAPTURE(p.x);
        CAPTURE(p.y);
        CHECK(on_road(m, add(p, n, 0.02)) != on_road(m, add(p, n, -0.02)));
      }
    }
  }
}

TEST_CASE("every boundary point of the road lies on a curb segment") {
  // Bisect random 3 m steps that start on the road and end off it (or the other way round)
  // down to the boundary; the boundary point must be on a curb, so the curbs miss no edge.
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const RoadMap m = town(name);
    constexpr int kChords = 64;
    const auto curbs = curb_segments(m, kChords);
    const double tolerance = sagitta(m.junction_setback - m.curb_offset, kChords) + 1e-6;
    std::mt19937_64 rng(12345);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    std::uniform_int_distribution<std::size_t> pick_node(0, m.nodes.size() - 1);
    std::size_t crossings = 0;
    for (int trial = 0; trial < 20000; ++trial) {
      // half the starts near a junction, half anywhere
      Vec2 p;
      if (trial % 2 == 0) {
        const Vec2 node = m.nodes[pick_node(rng)];
        p = {node.x + (unit(rng) - 0.5) * 20.0, node.y + (unit(rng) - 0.5) * 20.0};
      } else {
        const Box b = bounds(m, 10.0);
        p = {b.x0 + unit(rng) * (b.x1 - b.x0), b.y0 + unit(rng) * (b.y1 - b.y0)};
      }
      const double a = 2.0 * kPi * unit(rng);
      Vec2 q = add(p, Vec2{std::cos(a), std::sin(a)}, 3.0);
      const bool on_p = on_road(m, p);
      if (on_p == on_road(m, q)) continue;
      ++crossings;
      for (int i = 0; i < 40; ++i) {
        const Vec2 mid{0.5 * (p.x + q.x), 0.5 * (p.y + q.y)};
        (on_road(m, mid) == on_p ? p : q) = mid;
      }
      CAPTURE(p.x);
      CAPTURE(p.y);
      CHECK(distance_to_curbs(p, curbs) < tolerance);
    }
    MESSAGE(name << ": " << crossings << " boundary points found by bisection, all on curbs");
    CHECK(crossings > 1000);
  }
}

TEST_CASE("RoadMask agrees with on_road everywhere but within one cell diagonal of a curb") {
  for (const std::string name : {"town01", "town02"}) {
    CAPTURE(name);
    const RoadMap m = town(name);
    const RoadMask mask = RoadMask::build(m);
    constexpr double kCell = 0.1, kMargin = 5.0;
    CHECK(mask.inv_cell == doctest::Approx(1.0 / kCell));
    CHECK(mask.words.size() == (static_cast<std::size_t>(mask.width) * mask.height + 31) / 32);
    // the raster covers every node's junction square plus the margin
    const Box need = bounds(m, m.junction_setback + kMargin);
    CHECK(mask.origin_x <= need.x0);
    CHECK(mask.origin_y <= need.y0);
    CHECK(mask.origin_x + mask.width * kCell >= need.x1);
    CHECK(mask.origin_y + mask.height * kCell >= need.y1);

    const auto curbs = curb_segments(m, 64);
    const double near = std::sqrt(2.0) * kCell + 0.01;  // 0.15 m: a cell diagonal and a little
    std::mt19937_64 rng(2024);
    std::uniform_real_distribution<double> ux(mask.origin_x, mask.origin_x + mask.width * kCell);
    std::uniform_real_distribution<double> uy(mask.origin_y, mask.origin_y + mask.height * kCell);
    std::size_t on = 0, disagree = 0;
    for (int i = 0; i < 100000; ++i) {
      const Vec2 p{ux(rng), uy(rng)};
      const bool truth = on_road(m, p);
      on += truth ? 1 : 0;
      if (mask.on_road(static_cast<float>(p.x), static_cast<float>(p.y)) == truth) continue;
      ++disagree;
      CAPTURE(p.x);
      CAPTURE(p.y);
      CHECK(distance_to_curbs(p, curbs) < near);
    }
    MESSAGE(name << ": " << on << " of 100000 random points on the road; the mask differs at "
                 << disagree << ", all within " << near << " m of a curb");
    CHECK(on > 1000);
    // the mask and on_road agree exactly at cell centres
    for (int32_t iy = 0; iy < mask.height; iy += 37)
      for (int32_t ix = 0; ix < mask.width; ix += 41) {
        const Vec2 c{mask.origin_x + (ix + 0.5) * kCell, mask.origin_y + (iy + 0.5) * kCell};
        if (distance_to_curbs(c, curbs) < 1e-3) continue;
        CHECK(mask.on_road(static_cast<float>(c.x), static_cast<float>(c.y)) == on_road(m, c));
      }
  }
}

TEST_CASE("RoadMask: points outside the raster are off the road") {
  const RoadMap m = town("town02");
  const RoadMask mask = RoadMask::build(m);
  const float x0 = mask.origin_x, y0 = mask.origin_y;
  const float x1 = x0 + static_cast<float>(mask.width) / mask.inv_cell;
  const float y1 = y0 + static_cast<float>(mask.height) / mask.inv_cell;
  const float ym = 0.5f * (y0 + y1), xm = 0.5f * (x0 + x1);
  for (auto [x, y] :
       {std::pair{x0 - 0.05f, ym}, std::pair{x1 + 0.05f, ym}, std::pair{xm, y0 - 0.05f},
        std::pair{xm, y1 + 0.05f}, std::pair{-1e30f, 0.0f}, std::pair{1e30f, 1e30f},
        std::pair{std::numeric_limits<float>::quiet_NaN(), ym},
        std::pair{xm, std::numeric_limits<float>::infinity()}}) {
    CAPTURE(x);
    CAPTURE(y);
    CHECK(mask.cell_of(x, y) == -1);
    CHECK_FALSE(mask.on_road(x, y));
  }
  // the raster's own corners are cells, off the road in the margin
  CHECK(mask.cell_of(x0 + 0.01f, y0 + 0.01f) == 0);
  CHECK_FALSE(mask.on_road(x0 + 0.01f, y0 + 0.01f));
  // a mask with a coarser cell is still right at a lane centre
  const LaneGraph g(m);
  const RoadMask coarse = RoadMask::build(m, 0.5, 1.0);
  for (const Lane& l : g.lanes()) {
    const Vec2 p = l.piece.point(0.5 * l.piece.length);
    CHECK(coarse.on_road(static_cast<float>(p.x), static_cast<float>(p.y)));
    CHECK(mask.on_road(static_cast<float>(p.x), static_cast<float>(p.y)));
  }
  CHECK_THROWS_AS(RoadMask::build(m, 0.0), std::invalid_argument);
  CHECK_THROWS_AS(RoadMask::build(m, 0.1, -1.0), std::invalid_argument);
}
