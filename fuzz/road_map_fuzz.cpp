// The road-map loader: parse_road_map must return a map or throw std::invalid_argument, and
// a map it returns must build its lane graph and plan its routes (or refuse with
// std::invalid_argument), give its curbs to an Embree scene that a ray can hit and its
// roads to the car's raster.

#include "maps/curb_scene.hpp"
#include "maps/lane_graph.hpp"
#include "maps/road_geometry.hpp"
#include "maps/road_map.hpp"

#include <cstdint>
#include <stdexcept>
#include <string_view>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, std::size_t size) {
  const std::string_view json(reinterpret_cast<const char*>(data), size);
  mas::maps::RoadMap map;
  try {
    map = mas::maps::parse_road_map(json, "fuzz");
  } catch (const std::invalid_argument&) {
    return 0;
  }
  try {
    const mas::maps::LaneGraph graph(map);
    graph.plan_routes("");
  } catch (const std::invalid_argument&) {
    return 0;
  }
  const mas::maps::CurbScene scene(mas::maps::curb_segments(map));
  [[maybe_unused]] const mas::maps::RoadMask mask = mas::maps::RoadMask::build(map);
  if (!map.spawn_points.empty()) {
    const mas::maps::DenormalsZeroScope denormals;
    const mas::maps::Pose& p = map.spawn_points.front();
    scene.cast(static_cast<float>(p.x), static_cast<float>(p.y), 1.0f, 0.0f, 20.0f);
  }
  return 0;
}
