// Sim(3): similarity transforms x -> s R x + t, templated on the scalar so that
// the same code runs on double and inside Ceres autodiff (ceres::Jet).
//
// Tangent vector order (see docs/notation.md): xi = [rho(3), phi(3), sigma(1)]
//   rho   : translational part (not the translation itself; t = W(phi, sigma) rho)
//   phi   : rotation vector (axis * angle)
//   sigma : log of the scale, s = exp(sigma)
// Exp(xi) is the matrix exponential of the 4x4 Lie algebra element
//   [ phi^ + sigma I   rho ]
//   [ 0                0   ].
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>

namespace covor::fusion {

namespace detail {
// Scalar helpers that dispatch to ceres' overloads for Jets through ADL.
template <typename T>
T sq(const T& x) {
  return x * x;
}
// Small-value thresholds, on the squared magnitude.
constexpr double kSmallAngleSq = 1e-10;
constexpr double kSmallScale = 1e-5;

// Returns the scalar (non-derivative) part of a double or a ceres::Jet.
inline double scalarPart(double x) { return x; }
template <typename J>
double scalarPart(const J& x) {
  return x.a;
}
}  // namespace detail

template <typename T>
class Sim3 {
 public:
  using Scalar = T;
  using Vec3 = Eigen::Matrix<T, 3, 1>;
  using Mat3 = Eigen::Matrix<T, 3, 3>;
  using Mat4 = Eigen::Matrix<T, 4, 4>;
  using Tangent = Eigen::Matrix<T, 7, 1>;
  using Adjoint = Eigen::Matrix<T, 7, 7>;
  using Quat = Eigen::Quaternion<T>;

  /// Number of doubles in the parameter block: [qx qy qz qw tx ty tz log_s].
  static constexpr int kNumParameters = 8;
  static constexpr int kDoF = 7;

  Sim3() : q_(Quat::Identity()), t_(Vec3::Zero()), log_s_(T(0)) {}
  Sim3(const Quat& q, const Vec3& t, const T& log_s) : q_(q.normalized()), t_(t), log_s_(log_s) {}

  static Sim3 identity() { return Sim3(); }
  static Sim3 fromScale(const Mat3& R, const Vec3& t, const T& s) {
    using std::log;
    return Sim3(Quat(R), t, log(s));
  }

  /// Reads the 8-parameter layout [qx qy qz qw tx ty tz log_s].
  static Sim3 fromParams(const T* p) {
    Sim3 S;
    S.q_ = Quat(p[3], p[0], p[1], p[2]);  // Eigen's (w, x, y, z) constructor
    S.t_ = Vec3(p[4], p[5], p[6]);
    S.log_s_ = p[7];
    return S;
  }
  void toParams(T* p) const {
    p[0] = q_.x();
    p[1] = q_.y();
    p[2] = q_.z();
    p[3] = q_.w();
    p[4] = t_.x();
    p[5] = t_.y();
    p[6] = t_.z();
    p[7] = log_s_;
  }

  const Quat& quat() const { return q_; }
  Mat3 rotation() const { return q_.toRotationMatrix(); }
  const Vec3& translation() const { return t_; }
  T logScale() const { return log_s_; }
  T scale() const {
    using std::exp;
    return exp(log_s_);
  }
  Mat4 matrix() const {
    Mat4 M = Mat4::Identity();
    M.template topLeftCorner<3, 3>() = scale() * rotation();
    M.template topRightCorner<3, 1>() = t_;
    return M;
  }

  template <typename U>
  Sim3<U> cast() const {
    return Sim3<U>(q_.template cast<U>(), t_.template cast<U>(), U(log_s_));
  }

  Sim3 operator*(const Sim3& o) const {
    Sim3 r;
    r.q_ = q_ * o.q_;
    r.t_ = scale() * (q_ * o.t_) + t_;
    r.log_s_ = log_s_ + o.log_s_;
    return r;
  }
  Vec3 operator*(const Vec3& p) const { return scale() * (q_ * p) + t_; }

  Sim3 inverse() const {
    using std::exp;
    Sim3 r;
    r.q_ = q_.conjugate();
    r.log_s_ = -log_s_;
    r.t_ = -(exp(-log_s_) * (r.q_ * t_));
    return r;
  }

  /// Ad(S) such that S * Exp(xi) * S^-1 = Exp(Ad(S) xi).
  Adjoint adjoint() const {
    Adjoint A = Adjoint::Zero();
    const Mat3 R = rotation();
    A.template block<3, 3>(0, 0) = scale() * R;
    A.template block<3, 3>(0, 3) = hat(t_) * R;
    A.template block<3, 1>(0, 6) = -t_;
    A.template block<3, 3>(3, 3) = R;
    A(6, 6) = T(1);
    return A;
  }

  static Mat3 hat(const Vec3& v) {
    Mat3 m;
    m << T(0), -v.z(), v.y(), v.z(), T(0), -v.x(), -v.y(), v.x(), T(0);
    return m;
  }

  /// W(phi, sigma) = int_0^1 exp(sigma tau) Exp_SO3(tau phi) dtau; t = W rho.
  static Mat3 computeW(const Vec3& phi, const T& sigma) {
    using std::cos;
    using std::exp;
    using std::sin;
    using std::sqrt;
    const T theta_sq = phi.squaredNorm();
    const Mat3 Phi = hat(phi);
    const Mat3 Phi2 = Phi * Phi;
    const T es = exp(sigma);
    // a = int e^{sigma tau}; b = int tau e^{sigma tau}; c = int tau^2/2 e^{sigma tau}
    T a, b, c;
    const bool small_sigma = std::abs(detail::scalarPart(sigma)) < detail::kSmallScale;
    if (small_sigma) {
      a = T(1) + sigma / T(2) + sigma * sigma / T(6);
    } else {
      a = (es - T(1)) / sigma;
    }
    if (detail::scalarPart(theta_sq) < detail::kSmallAngleSq) {
      if (small_sigma) {
        b = T(0.5) + sigma / T(3) + sigma * sigma / T(8);
        c = T(1.0 / 6.0) + sigma / T(8) + sigma * sigma / T(30);
      } else {
        const T s2 = sigma * sigma;
        b = ((sigma - T(1)) * es + T(1)) / s2;
        c = (es * (s2 - T(2) * sigma + T(2)) - T(2)) / (T(2) * s2 * sigma);
      }
      return a * Mat3::Identity() + b * Phi + c * Phi2;
    }
    const T theta = sqrt(theta_sq);
    const T ct = cos(theta);
    const T st = sin(theta);
    const T den = sigma * sigma + theta_sq;
    const T Ic = (sigma * (es * ct - T(1)) + theta * es * st) / den;
    const T Is = (sigma * es * st - theta * (es * ct - T(1))) / den;
    b = Is / theta;
    c = (a - Ic) / theta_sq;
    return a * Mat3::Identity() + b * Phi + c * Phi2;
  }

  static Quat expSO3(const Vec3& phi) {
    using std::cos;
    using std::sin;
    using std::sqrt;
    const T theta_sq = phi.squaredNorm();
    if (detail::scalarPart(theta_sq) < detail::kSmallAngleSq) {
      // Second-order Taylor: exact value and first derivative at 0.
      const Vec3 v = phi * (T(0.5) - theta_sq / T(48));
      return Quat(T(1) - theta_sq / T(8), v.x(), v.y(), v.z());
    }
    const T theta = sqrt(theta_sq);
    const T half = theta / T(2);
    const Vec3 v = phi * (sin(half) / theta);
    return Quat(cos(half), v.x(), v.y(), v.z());
  }

  static Vec3 logSO3(const Quat& q_in) {
    using std::atan2;
    using std::sqrt;
    // Use the hemisphere w >= 0 so that theta is in [0, pi].
    Quat q = q_in;
    if (detail::scalarPart(q.w()) < 0.0) q.coeffs() = -q.coeffs();
    const Vec3 v = q.vec();
    const T n_sq = v.squaredNorm();
    const T w = q.w();
    if (detail::scalarPart(n_sq) < detail::kSmallAngleSq) {
      // theta ~ 2 n / w (1 - n^2 / (3 w^2))
      return v * (T(2) / w - T(2) * n_sq / (T(3) * w * w * w));
    }
    const T n = sqrt(n_sq);
    const T theta = T(2) * atan2(n, w);
    return v * (theta / n);
  }

  static Sim3 exp(const Tangent& xi) {
    const Vec3 rho = xi.template head<3>();
    const Vec3 phi = xi.template segment<3>(3);
    const T sigma = xi(6);
    Sim3 S;
    S.q_ = expSO3(phi);
    S.t_ = computeW(phi, sigma) * rho;
    S.log_s_ = sigma;
    return S;
  }

  Tangent log() const {
    Tangent xi;
    const Vec3 phi = logSO3(q_);
    const Mat3 W = computeW(phi, log_s_);
    xi.template head<3>() = W.inverse() * t_;
    xi.template segment<3>(3) = phi;
    xi(6) = log_s_;
    return xi;
  }

 private:
  Quat q_;
  Vec3 t_;
  T log_s_;
};

using Sim3d = Sim3<double>;
using Vec7 = Eigen::Matrix<double, 7, 1>;
using Mat7 = Eigen::Matrix<double, 7, 7>;

}  // namespace covor::fusion
