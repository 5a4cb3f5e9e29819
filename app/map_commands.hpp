#pragma once
// The map subcommands of `mas`:
//   mas routes --map town02 [--split test] [--waypoints FILE]
//       every route of a map as CSV on stdout: route,start,goal,length_m,timeout_s,waypoints
//       (split: a split of the map's routes, default all of them); --waypoints also writes
//       each route's waypoints as CSV route,k,x,y,s
//   mas map --map town02 --out DIR
//       the map's geometry as CSV files in DIR (lanes, curbs, spawn points, routes) and
//       DIR/<map>.png drawn from them by scripts/plot.py
//   mas traffic --map town01 --traffic dense [--worlds W] [--steps N] [--seed S] [--csv FILE]
//       scripted traffic alone (batch_env/traffic.hpp): progress every tenth of the run, then
//       the totals (collisions, watchdog respawns, goals, mean speed, longest stop); --csv
//       writes the progress rows; --boxes writes world 0's vehicles after the last step as
//       CSV vehicle,cx,cy,hx,hy,half_length,half_width,speed (a scene to draw); exits 1 if
//       any two vehicles collided

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <string>

namespace mas {

// Throws std::invalid_argument for an unknown map, a broken map file or a split it lacks.
void print_routes(std::FILE* out, const std::string& map, const std::string& split,
                  const std::string& waypoints_file);
// Writes the CSV files; returns the PNG's path for the plot script to draw.
std::filesystem::path export_map(const std::string& map, const std::filesystem::path& dir);

struct TrafficRunOptions {
  std::string map = "town01";
  std::string traffic = "dense";  // empty, regular, dense or a vehicle count
  std::size_t worlds = 1;
  std::size_t steps = 100000;
  uint64_t seed = 1;
  std::string csv;    // progress rows, if given
  std::string boxes;  // world 0's vehicles after the last step, if given
};
// Returns the exit status: 0, or 1 if vehicles collided. Throws std::invalid_argument for a
// bad map or traffic setting.
int run_traffic(const TrafficRunOptions& options);

}  // namespace mas
