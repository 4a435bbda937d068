#pragma once
// Planning geometry shared by the simulator and the controller: trees (discs the robot
// must not touch), waypoints, the robot's rectangular footprint. World frame, metres.

#include <vector>

#include "terrafe/core/se2.h"

namespace terrafe {

struct Tree {
  double x = 0.0;
  double y = 0.0;
  double radius = 0.2;
};

// The axis-aligned box that holds every tree's disc; `trees` must not be empty.
struct TreeBounds {
  double x_min = 0.0, x_max = 0.0, y_min = 0.0, y_max = 0.0;
};
TreeBounds BoundsOfTrees(const std::vector<Tree>& trees);

// A goal point; reached when the robot's centre comes within `radius`.
struct Waypoint {
  double x = 0.0;
  double y = 0.0;
  double radius = 1.0;
};

// True when the rectangle length × width centred at `pose` (length along its heading),
// grown by `margin` on every side, intersects the disc (cx, cy, radius). Touching counts.
bool FootprintIntersectsCircle(const Pose2& pose, double length, double width, double cx, double cy,
                               double radius, double margin = 0.0);

}  // namespace terrafe
