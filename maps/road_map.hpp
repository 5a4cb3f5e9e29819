#pragma once
// Road maps: the road graph of a town, its spawn poses and its named routes, read from the
// project's versioned JSON format (maps/data/README.md describes it; scripts/make_maps.py
// writes Town01 and Town02 from CARLA's public data).
//
// Frame: right-handed metres, z up; yaw in radians counter-clockwise from +x. Traffic drives
// on the right: a lane's centre lies lane_offset to the right of its road's centreline.
// Roads are two-way, axis-aligned and meet at nodes (junctions and corners).

#include <array>
#include <cstddef>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace mas::maps {

struct Vec2 {
  double x = 0, y = 0;
};

struct Pose {
  double x = 0, y = 0;
  double yaw = 0;  // radians, counter-clockwise from +x
};

// A start/goal pair of spawn-pose indices, e.g. one of the NoCrash benchmark's routes.
struct RouteSpec {
  std::string name;
  std::string split;  // "train", "test", ...
  std::size_t start = 0, goal = 0;
};

struct RoadMap {
  std::string name;
  double lane_width = 4.0;                        // m, one driving lane per direction
  double lane_offset = 2.0;                       // m, lane centre from the road centreline
  double curb_offset = 4.25;                      // m, curb from the road centreline
  double junction_setback = 6.5;                  // m, where straight lanes end, from the node
  std::vector<Vec2> nodes;                        // (nodes)
  std::vector<std::array<std::size_t, 2>> roads;  // (roads) node ids, two-way
  std::vector<Pose> spawn_points;                 // (spawns)
  std::vector<RouteSpec> routes;                  // (routes)
};

inline constexpr int kRoadMapVersion = 1;

// Parses and validates a map. Throws std::invalid_argument naming the source, the field
// (e.g. "roads[3][1]") and the offending value for anything malformed, truncated,
// inconsistent or hostile (too deep, too large, non-finite numbers).
RoadMap parse_road_map(std::string_view json_text, const std::string& source = "map");
RoadMap load_road_map(const std::filesystem::path& file);

// The folder of the shipped maps: $MAS_MAP_DIR, else the source tree's maps/data.
std::filesystem::path map_dir();
// A map name ("town01") is map_dir() / "town01.json"; anything with a '/' or ending in
// ".json" is a path.
std::filesystem::path resolve_map(std::string_view name_or_path);

}  // namespace mas::maps
