#include <ceres/jet.h>
#include <ceres/manifold_test_utils.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "covor/fusion/sim3.h"
#include "covor/fusion/sim3_manifold.h"

using covor::fusion::Sim3;
using covor::fusion::Sim3d;
using covor::fusion::Vec7;

namespace {
constexpr unsigned kSeed = 20261213;

Vec7 randomTangent(std::mt19937& rng, double trans, double rot, double log_s) {
  std::normal_distribution<double> n(0.0, 1.0);
  Vec7 xi;
  for (int i = 0; i < 3; ++i) xi(i) = trans * n(rng);
  for (int i = 3; i < 6; ++i) xi(i) = rot * n(rng);
  xi(6) = log_s * n(rng);
  return xi;
}

double dist(const Sim3d& a, const Sim3d& b) { return (a.matrix() - b.matrix()).norm(); }
}  // namespace

TEST(Sim3, GroupAxioms) {
  std::printf("seed %u\n", kSeed);
  std::mt19937 rng(kSeed);
  for (int i = 0; i < 100; ++i) {
    const Sim3d A = Sim3d::exp(randomTangent(rng, 5, 1, 1));
    const Sim3d B = Sim3d::exp(randomTangent(rng, 5, 1, 1));
    const Sim3d C = Sim3d::exp(randomTangent(rng, 5, 1, 1));
    EXPECT_LT(dist((A * B) * C, A * (B * C)), 1e-9 * (1 + (A * B * C).matrix().norm()));
    EXPECT_LT(dist(A * A.inverse(), Sim3d()), 1e-10);
    EXPECT_LT(dist(A.inverse() * A, Sim3d()), 1e-10);
    EXPECT_LT(dist(A * Sim3d(), A), 1e-12);
    const Eigen::Vector3d p(1, -2, 3);
    EXPECT_LT(((A * B) * p - A * (B * p)).norm(), 1e-9 * (1 + (A * (B * p)).norm()));
    // Matrix form agrees with the action.
    const Eigen::Vector4d ph(p.x(), p.y(), p.z(), 1);
    EXPECT_LT(((A.matrix() * ph).head<3>() - A * p).norm(), 1e-9 * (1 + (A * p).norm()));
  }
}

TEST(Sim3, ExpLogIdentityEverywhere) {
  std::mt19937 rng(kSeed + 1);
  std::uniform_real_distribution<double> u(-1, 1);
  // Near zero, generic, near pi, and scales 1e-3 .. 1e3.
  const std::vector<double> angles = {0.0, 1e-9, 1e-6, 1e-3, 0.5, 2.0, M_PI - 1e-3, M_PI - 1e-7};
  const std::vector<double> log_scales = {0.0,  1e-9, -1e-6, 1e-4,          0.3,
                                          -2.0, std::log(1e-3), std::log(1e3)};
  for (double th : angles) {
    for (double ls : log_scales) {
      for (int r = 0; r < 5; ++r) {
        Eigen::Vector3d axis(u(rng), u(rng), u(rng));
        axis.normalize();
        Vec7 xi;
        xi << u(rng) * 3, u(rng) * 3, u(rng) * 3, axis * th, ls;
        const Sim3d S = Sim3d::exp(xi);
        const Vec7 back = S.log();
        EXPECT_LT((back - xi).norm(), 1e-7 * (1 + xi.norm())) << "theta " << th << " ls " << ls;
        EXPECT_LT(dist(Sim3d::exp(back), S), 1e-8 * (1 + S.matrix().norm()));
      }
    }
  }
}

TEST(Sim3, ExpMatchesMatrixExponentialSeries) {
  std::mt19937 rng(kSeed + 2);
  for (int i = 0; i < 20; ++i) {
    const Vec7 xi = randomTangent(rng, 1, 0.7, 0.5);
    Eigen::Matrix4d X = Eigen::Matrix4d::Zero();
    X.topLeftCorner<3, 3>() = Sim3d::hat(xi.segment<3>(3)) + xi(6) * Eigen::Matrix3d::Identity();
    X.topRightCorner<3, 1>() = xi.head<3>();
    Eigen::Matrix4d E = Eigen::Matrix4d::Identity(), term = Eigen::Matrix4d::Identity();
    for (int k = 1; k < 40; ++k) {
      term = term * X / k;
      E += term;
    }
    EXPECT_LT((E - Sim3d::exp(xi).matrix()).norm(), 1e-9);
  }
}

TEST(Sim3, Adjoint) {
  std::mt19937 rng(kSeed + 3);
  for (int i = 0; i < 50; ++i) {
    const Sim3d S = Sim3d::exp(randomTangent(rng, 4, 1.5, 1));
    const Vec7 xi = randomTangent(rng, 0.5, 0.5, 0.3);
    const Sim3d lhs = S * Sim3d::exp(xi) * S.inverse();
    const Sim3d rhs = Sim3d::exp(S.adjoint() * xi);
    EXPECT_LT(dist(lhs, rhs), 1e-8 * (1 + lhs.matrix().norm()));
  }
}

TEST(Sim3, WorksWithJets) {
  using J = ceres::Jet<double, 7>;
  Eigen::Matrix<J, 7, 1> xi;
  const double v[7] = {0.3, -0.2, 0.1, 0.2, 0.1, -0.3, 0.05};
  for (int i = 0; i < 7; ++i) xi(i) = J(v[i], i);
  const Sim3<J> S = Sim3<J>::exp(xi);
  const auto back = S.log();
  for (int i = 0; i < 7; ++i) {
    EXPECT_NEAR(back(i).a, v[i], 1e-12);
    // d log(exp(xi)) / d xi = I
    for (int j = 0; j < 7; ++j) EXPECT_NEAR(back(i).v[j], i == j ? 1.0 : 0.0, 1e-9);
  }
}

TEST(Sim3, JetDerivativeAtIdentityMatchesNumeric) {
  // d/d xi of (Exp(xi) * p) at 0, Jet vs central differences.
  using J = ceres::Jet<double, 7>;
  Eigen::Matrix<J, 7, 1> xi;
  for (int i = 0; i < 7; ++i) xi(i) = J(0.0, i);
  const Eigen::Vector3d p(0.7, -1.1, 2.3);
  const Eigen::Matrix<J, 3, 1> q = Sim3<J>::exp(xi) * p.cast<J>();
  for (int j = 0; j < 7; ++j) {
    Vec7 d = Vec7::Zero();
    d(j) = 1e-6;
    const Eigen::Vector3d num = (Sim3d::exp(d) * p - Sim3d::exp(-d) * p) / 2e-6;
    for (int i = 0; i < 3; ++i) EXPECT_NEAR(q(i).v[j], num(i), 1e-6);
  }
}

TEST(Sim3Manifold, Invariants) {
  using namespace ceres;  // the invariant macro names ceres' helpers unqualified
  auto m = covor::fusion::makeSim3Manifold();
  const ceres::Manifold& mm = *m;
  std::mt19937 rng(kSeed + 4);
  for (int i = 0; i < 10; ++i) {
    const Sim3d S = Sim3d::exp(randomTangent(rng, 3, i == 9 ? 0.0 : 1.0, 0.5));
    Eigen::Matrix<double, 8, 1> x;
    S.toParams(x.data());
    const Vec7 delta = randomTangent(rng, 0.1, 0.1, 0.05);
    Eigen::Matrix<double, 8, 1> y;
    S.toParams(y.data());
    (Sim3d::exp(randomTangent(rng, 1, 1, 0.2)) * S).toParams(y.data());
    EXPECT_THAT_MANIFOLD_INVARIANTS_HOLD(mm, x, delta, y, 1e-9);
  }
}

TEST(Sim3Manifold, NearPi) {
  using namespace ceres;
  auto m = covor::fusion::makeSim3Manifold();
  const ceres::Manifold& mm = *m;
  Vec7 xi;
  xi << 1, 2, 3, 0, 0, M_PI - 1e-4, 0.2;
  const Sim3d S = Sim3d::exp(xi);
  Eigen::Matrix<double, 8, 1> x, y;
  S.toParams(x.data());
  Vec7 small;
  small << 0.01, 0.0, 0.0, 0.0, 0.0, 1e-3, 0.01;
  (Sim3d::exp(small) * S).toParams(y.data());
  Vec7 delta;
  delta << 0.01, -0.01, 0.02, 0.001, 0.001, 0.0005, -0.01;
  EXPECT_THAT_MANIFOLD_INVARIANTS_HOLD(mm, x, delta, y, 1e-8);
}

TEST(Sim3Manifold, HugeStepsStayFiniteAndScaleStaysBounded) {
  // Ceres evaluates Plus(x, -gradient) for its convergence test: a large
  // finite step must succeed with a finite state, or the solve ends. A log
  // scale beyond kMaxLogScale (found by tests/fuzz: -2248 after garbage
  // ranges, so the scale underflowed to 0 and every residual was NaN) is
  // clamped; within it, Plus is exact.
  using covor::fusion::kMaxLogScale;
  auto m = covor::fusion::makeSim3Manifold();
  Vec7 xi;
  xi << 1, 2, 3, 0.1, -0.2, 0.3, 0.5;
  Eigen::Matrix<double, 8, 1> x, y;
  Sim3d::exp(xi).toParams(x.data());
  for (const double sigma : {1e6, -1e6, 1e300, -1e300}) {
    Vec7 d = Vec7::Zero();
    d(6) = sigma;
    d(0) = 1e8;
    ASSERT_TRUE(m->Plus(x.data(), d.data(), y.data())) << sigma;
    EXPECT_TRUE(y.allFinite()) << sigma;
    EXPECT_DOUBLE_EQ(std::abs(y(7)), kMaxLogScale) << sigma;
  }
  Vec7 d = Vec7::Zero();
  d(6) = kMaxLogScale - 1.0;
  ASSERT_TRUE(m->Plus(x.data(), d.data(), y.data()));
  EXPECT_NEAR(y(7), 0.5 + kMaxLogScale - 1.0, 1e-12);
  d(6) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(m->Plus(x.data(), d.data(), y.data()));
}
