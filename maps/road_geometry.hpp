#pragma once
// Where the road is: the drivable region of a map, its curbs as 2-D segments, and a bit
// raster of the region for fast per-agent lookups.
//
// The region is the union of the road strips (|lateral| <= curb_offset between the
// junctions) and the junction squares (|dx|, |dy| <= junction_setback around a node), each
// square cut back to curb_offset on a side with no road and rounded at the corner between two
// roads by a curb arc of radius setback - curb_offset (2.25 m in the shipped towns) centred
// on the square's corner. The curbs are exactly its boundary: straight along the strips and
// across the missing arms, arcs (as short chords) at the corners.

#include "maps/road_map.hpp"

#include <cstdint>
#include <vector>

namespace mas::maps {

struct Segment {
  Vec2 a, b;
};

// Whether (x, y) lies in the drivable region, computed from the geometry.
bool on_road(const RoadMap& map, Vec2 p);

// The curbs as segments; every corner arc becomes `arc_chords` chords.
std::vector<Segment> curb_segments(const RoadMap& map, int arc_chords = 8);

// The drivable region sampled at cell centres: bit (iy * width + ix) is 1 where the centre of
// cell (ix, iy) is on the road. Cells outside the raster are off the road.
struct RoadMask {
  float origin_x = 0, origin_y = 0;  // m, lower-left corner of cell (0, 0)
  float inv_cell = 0;                // cells per metre
  int32_t width = 0, height = 0;     // cells
  std::vector<uint32_t> words;       // (ceil(width * height / 32)) the bits, 32 per word

  static RoadMask build(const RoadMap& map, double cell = 0.1, double margin = 5.0);

  // The cell index of a point, or -1 outside the raster. The SIMD lookup in batch_env/car
  // computes the same float operations.
  int64_t cell_of(float x, float y) const {
    const float fx = (x - origin_x) * inv_cell, fy = (y - origin_y) * inv_cell;
    if (!(fx >= 0.0f && fy >= 0.0f && fx < static_cast<float>(width) &&
          fy < static_cast<float>(height)))
      return -1;
    return static_cast<int64_t>(static_cast<int32_t>(fy)) * width + static_cast<int32_t>(fx);
  }
  bool on_road(float x, float y) const {
    const int64_t c = cell_of(x, y);
    return c >= 0 && ((words[static_cast<std::size_t>(c >> 5)] >> (c & 31)) & 1u) != 0;
  }
};

}  // namespace mas::maps
