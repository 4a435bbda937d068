#pragma once
// A driving log in memory: the content of one run folder (odom.csv, cmd_vel.csv,
// optional triggers.csv), as recorded by a robot or written by the simulator.
// Times are seconds on the recording clock; velocities are in the body frame.

#include <string>
#include <vector>

namespace terrafe {

// One odom.csv row: Time,time,xPos,yPos,yaw,xVel,yVel,zAngVel.
struct OdomSample {
  double record_time = 0.0;  // "Time": when the message was recorded
  double stamp = 0.0;        // "time": when the measurement was taken
  double x = 0.0;            // world frame, m
  double y = 0.0;
  double yaw = 0.0;          // rad, as logged (may be wrapped)
  double vx = 0.0;           // body frame, m/s
  double vy = 0.0;
  double wz = 0.0;           // rad/s
};

// One cmd_vel.csv row: Time,linear.x,linear.y,linear.z,angular.x,angular.y,angular.z.
// Only linear.x and angular.z drive a ground robot; the others are kept for round trips.
struct CommandSample {
  double time = 0.0;
  double linear_x = 0.0;
  double linear_y = 0.0;
  double linear_z = 0.0;
  double angular_x = 0.0;
  double angular_y = 0.0;
  double angular_z = 0.0;
};

// One triggers.csv row: the terrain in force from `time` on.
struct TerrainTrigger {
  double time = 0.0;
  std::string scene;
};

struct DrivingLog {
  std::string name;  // usually the run folder's name
  std::vector<OdomSample> odom;
  std::vector<CommandSample> commands;
  std::vector<TerrainTrigger> triggers;
};

}  // namespace terrafe
