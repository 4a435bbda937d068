#include "terrafe/core/planning_geometry.h"

#include <algorithm>
#include <cmath>

namespace terrafe {

bool FootprintIntersectsCircle(const Pose2& pose, double length, double width, double cx, double cy,
                               double radius, double margin) {
  // Circle centre in the footprint frame, then the distance to the (grown) rectangle.
  const double dx = cx - pose.x;
  const double dy = cy - pose.y;
  const double c = std::cos(pose.psi);
  const double s = std::sin(pose.psi);
  const double lx = c * dx + s * dy;
  const double ly = -s * dx + c * dy;
  const double hx = 0.5 * length;
  const double hy = 0.5 * width;
  const double ex = std::max(std::abs(lx) - hx, 0.0);
  const double ey = std::max(std::abs(ly) - hy, 0.0);
  const double reach = radius + margin;
  return ex * ex + ey * ey <= reach * reach;
}

TreeBounds BoundsOfTrees(const std::vector<Tree>& trees) {
  TreeBounds b{trees.at(0).x, trees[0].x, trees[0].y, trees[0].y};
  for (const Tree& t : trees) {
    b.x_min = std::min(b.x_min, t.x - t.radius);
    b.x_max = std::max(b.x_max, t.x + t.radius);
    b.y_min = std::min(b.y_min, t.y - t.radius);
    b.y_max = std::max(b.y_max, t.y + t.radius);
  }
  return b;
}

}  // namespace terrafe
