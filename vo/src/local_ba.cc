// Sliding-window bundle adjustment: the only TU of vo/ with Ceres autodiff.
#include <ceres/autodiff_cost_function.h>
#include <ceres/loss_function.h>
#include <ceres/problem.h>
#include <ceres/rotation.h>
#include <ceres/solver.h>

#include "covor/vo/mono_vo.h"

namespace covor::vo {
namespace {
struct Reprojection {
  double u, v, fx, fy, cx, cy;
  template <typename T>
  bool operator()(const T* pose, const T* point, T* r) const {
    T p[3];
    ceres::AngleAxisRotatePoint(pose, point, p);
    p[0] += pose[3];
    p[1] += pose[4];
    p[2] += pose[5];
    if (p[2] < T(1e-6)) p[2] = T(1e-6);
    r[0] = T(fx) * p[0] / p[2] + T(cx) - T(u);
    r[1] = T(fy) * p[1] / p[2] + T(cy) - T(v);
    return true;
  }
};
}  // namespace

void bundleAdjust(std::vector<std::array<double, 6>>& poses, std::vector<std::array<double, 3>>& points,
                  const std::vector<BaObservation>& obs, const PinholeCamera& cam, int fixed, int max_iterations) {
  ceres::Problem problem;
  ceres::HuberLoss* loss = new ceres::HuberLoss(2.0);  // owned by the problem
  for (const auto& o : obs) {
    auto* cost = new ceres::AutoDiffCostFunction<Reprojection, 2, 6, 3>(
        new Reprojection{o.u, o.v, cam.fx, cam.fy, cam.cx, cam.cy});
    problem.AddResidualBlock(cost, loss, poses[static_cast<std::size_t>(o.kf)].data(),
                             points[static_cast<std::size_t>(o.point)].data());
  }
  for (int k = 0; k < std::min<int>(fixed, static_cast<int>(poses.size())); ++k)
    if (problem.HasParameterBlock(poses[static_cast<std::size_t>(k)].data()))
      problem.SetParameterBlockConstant(poses[static_cast<std::size_t>(k)].data());
  ceres::Solver::Options so;
  so.linear_solver_type = ceres::SPARSE_SCHUR;
  so.max_num_iterations = max_iterations;
  so.num_threads = 1;
  so.logging_type = ceres::SILENT;
  ceres::Solver::Summary summary;
  ceres::Solve(so, &problem, &summary);
}

}  // namespace covor::vo
