// Readers and writers of trajectory files.
//  * KITTI poses: 12 numbers per line, row-major [R|t] = T_W_Ck (optionally
//    prefixed by a "name:" label as in calib files), plus times.txt.
//  * TUM: "timestamp tx ty tz qx qy qz qw", '#' comments (the format evo reads).
// Errors throw std::runtime_error naming the file and line.
#pragma once

#include <string>
#include <vector>

#include "covor/fusion/sim3.h"

namespace covor::vo {

struct StampedPose {
  double t = 0.0;
  fusion::Sim3d S_W_C;  ///< pose (maps camera points into W); scale 1 for rigid poses
};
using Trajectory = std::vector<StampedPose>;

/// Reads a KITTI times.txt: one time per line, each later than the one
/// before ('#' comments and blank lines skipped).
std::vector<double> readTimes(const std::string& path);

/// Reads a KITTI pose file. Times are taken from times_path when given
/// (must have as many lines), else 0.1 s apart.
Trajectory readKitti(const std::string& poses_path, const std::string& times_path = "");
Trajectory readTum(const std::string& path);
/// Reads TUM if the first data line has 8 fields, KITTI if it has 12 (or 13 with a label).
Trajectory readAny(const std::string& path, const std::string& times_path = "");

/// Writes TUM lines; the scale of S_W_C is dropped (only the rigid part is written).
void writeTum(const std::string& path, const Trajectory& traj);
void writeKitti(const std::string& path, const Trajectory& traj);

/// Pose at time t, interpolated (linear translation, slerp rotation, linear log-scale)
/// between the samples that bracket t; clamps outside. traj must be sorted by t.
fusion::Sim3d interpolate(const Trajectory& traj, double t);

/// Sum of distances between consecutive positions.
double pathLength(const Trajectory& traj);

}  // namespace covor::vo
