#include "maps/road_geometry.hpp"

#include <fmt/core.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <stdexcept>

namespace mas::maps {

namespace {

// The four arm directions of a node, counter-clockwise: E, N, W, S.
constexpr std::array<Vec2, 4> kDir = {Vec2{1, 0}, Vec2{0, 1}, Vec2{-1, 0}, Vec2{0, -1}};

int direction(Vec2 from, Vec2 to) {
  if (std::abs(to.y - from.y) < 1e-6) return to.x > from.x ? 0 : 2;
  return to.y > from.y ? 1 : 3;
}

// arms[node][d]: a road leaves the node in direction kDir[d].
std::vector<std::array<bool, 4>> node_arms(const RoadMap& m) {
  std::vector<std::array<bool, 4>> arms(m.nodes.size(), {false, false, false, false});
  for (const auto& [a, b] : m.roads) {
    arms[a][static_cast<std::size_t>(direction(m.nodes[a], m.nodes[b]))] = true;
    arms[b][static_cast<std::size_t>(direction(m.nodes[b], m.nodes[a]))] = true;
  }
  return arms;
}

struct Box {
  double x0, y0, x1, y1;
  bool contains(Vec2 p) const { return p.x >= x0 && p.x <= x1 && p.y >= y0 && p.y <= y1; }
};

// A quarter disc of sidewalk at a junction corner: inside the circle and beyond both curbs.
struct Corner {
  Vec2 centre;  // the junction square's corner
  Vec2 d1, d2;  // the two arms' directions
  Vec2 node;
  double radius;
  bool contains(Vec2 p, double curb) const {
    const Vec2 r{p.x - node.x, p.y - node.y};
    return r.x * d1.x + r.y * d1.y > curb && r.x * d2.x + r.y * d2.y > curb &&
           std::hypot(p.x - centre.x, p.y - centre.y) < radius;
  }
};

struct Region {
  std::vector<Box> boxes;
  std::vector<Corner> corners;
};

Region region(const RoadMap& m) {
  const double s = m.junction_setback, c = m.curb_offset;
  Region g;
  for (const auto& [a, b] : m.roads) {
    const Vec2 pa = m.nodes[a], pb = m.nodes[b];
    if (std::abs(pa.y - pb.y) < 1e-6)
      g.boxes.push_back({std::min(pa.x, pb.x) + s, pa.y - c, std::max(pa.x, pb.x) - s, pa.y + c});
    else
      g.boxes.push_back({pa.x - c, std::min(pa.y, pb.y) + s, pa.x + c, std::max(pa.y, pb.y) - s});
  }
  const auto arms = node_arms(m);
  for (std::size_t n = 0; n < m.nodes.size(); ++n) {
    const Vec2 p = m.nodes[n];
    const auto& arm = arms[n];
    g.boxes.push_back({p.x - (arm[2] ? s : c), p.y - (arm[3] ? s : c), p.x + (arm[0] ? s : c),
                       p.y + (arm[1] ? s : c)});
    for (std::size_t d = 0; d < 4; ++d) {
      const std::size_t e = (d + 1) % 4;
      if (!arm[d] || !arm[e]) continue;
      const Vec2 d1 = kDir[d], d2 = kDir[e];
      g.corners.push_back({{p.x + s * (d1.x + d2.x), p.y + s * (d1.y + d2.y)}, d1, d2, p, s - c});
    }
  }
  return g;
}

}  // namespace

bool on_road(const RoadMap& m, Vec2 p) {
  const Region g = region(m);
  for (const Corner& k : g.corners)
    if (k.contains(p, m.curb_offset)) return false;
  return std::any_of(g.boxes.begin(), g.boxes.end(), [&](const Box& b) { return b.contains(p); });
}

std::vector<Segment> curb_segments(const RoadMap& m, int arc_chords) {
  if (arc_chords < 1) throw std::invalid_argument("curb_segments: arc_chords must be >= 1");
  const double s = m.junction_setback, c = m.curb_offset;
  std::vector<Segment> out;
  auto add = [&](Vec2 a, Vec2 b) { out.push_back({a, b}); };
  for (const auto& [a, b] : m.roads) {
    const Vec2 pa = m.nodes[a], pb = m.nodes[b];
    const double len = std::hypot(pb.x - pa.x, pb.y - pa.y);
    const Vec2 u{(pb.x - pa.x) / len, (pb.y - pa.y) / len}, n{-u.y, u.x};
    for (double side : {-c, c})
      add({pa.x + s * u.x + side * n.x, pa.y + s * u.y + side * n.y},
          {pb.x - s * u.x + side * n.x, pb.y - s * u.y + side * n.y});
  }
  const auto arms = node_arms(m);
  for (std::size_t k = 0; k < m.nodes.size(); ++k) {
    const Vec2 p = m.nodes[k];
    const auto& arm = arms[k];
    auto at = [&](Vec2 along, double da, Vec2 across, double db) {
      return Vec2{p.x + da * along.x + db * across.x, p.y + da * along.y + db * across.y};
    };
    for (std::size_t d = 0; d < 4; ++d) {
      const Vec2 dir = kDir[d];
      if (!arm[d]) {
        // The curb across a missing arm, from where it meets the side arms' curbs.
        const std::size_t left = (d + 1) % 4, right = (d + 3) % 4;
        add(at(dir, c, kDir[left], arm[left] ? s : c), at(dir, c, kDir[right], arm[right] ? s : c));
        continue;
      }
      const std::size_t e = (d + 1) % 4;
      if (!arm[e]) continue;
      // The corner arc between arm d and arm e: centre at the square's corner.
      const Vec2 d2 = kDir[e];
      const Vec2 centre = at(dir, s, d2, s);
      const double r = s - c;
      for (int i = 0; i < arc_chords; ++i) {
        auto arc = [&](int j) {
          const double t = 0.5 * std::numbers::pi * j / arc_chords;
          // from (s along d, c along e) to (c along d, s along e), bulging towards the node
          return Vec2{centre.x - r * (std::sin(t) * dir.x + std::cos(t) * d2.x),
                      centre.y - r * (std::sin(t) * dir.y + std::cos(t) * d2.y)};
        };
        add(arc(i), arc(i + 1));
      }
    }
  }
  return out;
}

RoadMask RoadMask::build(const RoadMap& m, double cell, double margin) {
  if (!(cell > 0.0) || !(margin >= 0.0))
    throw std::invalid_argument("RoadMask: cell must be > 0, margin >= 0");
  double x0 = m.nodes[0].x, x1 = x0, y0 = m.nodes[0].y, y1 = y0;
  for (const Vec2& p : m.nodes) {
    x0 = std::min(x0, p.x), x1 = std::max(x1, p.x);
    y0 = std::min(y0, p.y), y1 = std::max(y1, p.y);
  }
  const double pad = m.junction_setback + margin;
  RoadMask mask;
  mask.origin_x = static_cast<float>(std::floor(x0 - pad));
  mask.origin_y = static_cast<float>(std::floor(y0 - pad));
  mask.inv_cell = static_cast<float>(1.0 / cell);
  const double w = std::ceil((x1 + pad - mask.origin_x) / cell),
               h = std::ceil((y1 + pad - mask.origin_y) / cell);
  // Cell indices are int32 and the lookup compares float cell coordinates with the size.
  if (w * h >= 2147483648.0 || w >= 16777216.0 || h >= 16777216.0)
    throw std::invalid_argument(fmt::format(
        "RoadMask: {} needs {:.0f} x {:.0f} cells of {} m, more than 2^31", m.name, w, h, cell));
  mask.width = static_cast<int32_t>(w);
  mask.height = static_cast<int32_t>(h);
  const std::size_t cells =
      static_cast<std::size_t>(mask.width) * static_cast<std::size_t>(mask.height);
  mask.words.assign((cells + 31) / 32, 0u);
  // A cell's centre as the lookup sees it: the float cell index, back to metres.
  auto centre = [&](int32_t ix, int32_t iy) {
    return Vec2{mask.origin_x + (ix + 0.5) * cell, mask.origin_y + (iy + 0.5) * cell};
  };
  auto set = [&](int32_t ix, int32_t iy, bool on) {
    const std::size_t i = static_cast<std::size_t>(iy) * static_cast<std::size_t>(mask.width) +
                          static_cast<std::size_t>(ix);
    if (on)
      mask.words[i >> 5] |= 1u << (i & 31);
    else
      mask.words[i >> 5] &= ~(1u << (i & 31));
  };
  auto cells_of = [&](double lo, double hi, double origin, int32_t n) {
    const auto a = static_cast<int32_t>(
        std::clamp(std::floor((lo - origin) / cell - 0.5), 0.0, double(n - 1)));
    const auto b =
        static_cast<int32_t>(std::clamp(std::ceil((hi - origin) / cell - 0.5), 0.0, double(n - 1)));
    return std::pair{a, b};
  };
  const Region g = region(m);
  for (const Box& b : g.boxes) {
    const auto [ix0, ix1] = cells_of(b.x0, b.x1, mask.origin_x, mask.width);
    const auto [iy0, iy1] = cells_of(b.y0, b.y1, mask.origin_y, mask.height);
    for (int32_t iy = iy0; iy <= iy1; ++iy)
      for (int32_t ix = ix0; ix <= ix1; ++ix)
        if (b.contains(centre(ix, iy))) set(ix, iy, true);
  }
  for (const Corner& k : g.corners) {
    const auto [ix0, ix1] =
        cells_of(k.centre.x - k.radius, k.centre.x + k.radius, mask.origin_x, mask.width);
    const auto [iy0, iy1] =
        cells_of(k.centre.y - k.radius, k.centre.y + k.radius, mask.origin_y, mask.height);
    for (int32_t iy = iy0; iy <= iy1; ++iy)
      for (int32_t ix = ix0; ix <= ix1; ++ix)
        if (k.contains(centre(ix, iy), m.curb_offset)) set(ix, iy, false);
  }
  return mask;
}

}  // namespace mas::maps
