#pragma once
// The curbs of a map as an Embree 3 scene: one vertical quad (z in [0, kCurbHeight]) per curb
// segment, stretched 0.2 mm past both ends so that no ray slips between two quads, built once
// (single-threaded, so the same BVH every time) and shared read-only by every agent and thread.
//
// Rays are horizontal at z = kRayHeight. Embree asks for flush-to-zero and
// denormals-are-zero in every thread that casts rays; DenormalsZeroScope sets both for a
// scope and restores the caller's MXCSR after it, so code outside the scope keeps IEEE
// denormals.

#include "maps/road_geometry.hpp"

#include <embree3/rtcore.h>

#include <cstdint>
#include <vector>

namespace mas::maps {

inline constexpr float kCurbHeight = 1.0f;  // m
inline constexpr float kRayHeight = 0.5f;   // m

class DenormalsZeroScope {
 public:
  DenormalsZeroScope();
  ~DenormalsZeroScope();
  DenormalsZeroScope(const DenormalsZeroScope&) = delete;
  DenormalsZeroScope& operator=(const DenormalsZeroScope&) = delete;

 private:
  unsigned int saved_;
};

class CurbScene {
 public:
  // Throws std::runtime_error with Embree's message if the device or the build fails.
  explicit CurbScene(const std::vector<Segment>& curbs);
  ~CurbScene();
  CurbScene(const CurbScene&) = delete;
  CurbScene& operator=(const CurbScene&) = delete;

  RTCScene scene() const { return scene_; }
  std::size_t quads() const { return quads_; }

  // Distance to the first curb along the unit direction (dx, dy) from (x, y), or range if
  // none is nearer: one rtcIntersect1. The caller holds a DenormalsZeroScope.
  float cast(float x, float y, float dx, float dy, float range) const;

  // The same for a packet of 16 rays, lane k active where valid[k] == -1: one rtcIntersect16.
  // dist[k] is written for active lanes only.
  void cast16(const int* valid, const float* x, const float* y, const float* dx, const float* dy,
              float range, float* dist) const;

 private:
  RTCDevice device_ = nullptr;
  RTCScene scene_ = nullptr;
  std::size_t quads_ = 0;
};

}  // namespace mas::maps
