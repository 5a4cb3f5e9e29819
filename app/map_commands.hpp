#pragma once
// The map subcommands of `mas`:
//   mas routes --map town02 [--split test] [--waypoints FILE]
//       every route of a map as CSV on stdout: route,start,goal,length_m,timeout_s,waypoints
//       (split: a split of the map's routes, default all of them); --waypoints also writes
//       each route's waypoints as CSV route,k,x,y,s
//   mas map --map town02 --out DIR
//       the map's geometry as CSV files in DIR (lanes, curbs, spawn points, routes) and
//       DIR/<map>.png drawn from them by scripts/plot.py

#include <cstdio>
#include <filesystem>
#include <string>

namespace mas {

// Throws std::invalid_argument for an unknown map, a broken map file or a split it lacks.
void print_routes(std::FILE* out, const std::string& map, const std::string& split,
                  const std::string& waypoints_file);
// Writes the CSV files; returns the PNG's path for the plot script to draw.
std::filesystem::path export_map(const std::string& map, const std::filesystem::path& dir);

}  // namespace mas
