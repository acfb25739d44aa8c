#include "geometry/se3_eigen.h"

#include <Eigen/SVD>

#include <algorithm>
#include <cmath>

namespace rdvo::geometry {
namespace {
constexpr double kTaylorTheta = 1e-4;
}  // namespace

Eigen::Matrix3d HatEigen(const Eigen::Vector3d& v) {
  Eigen::Matrix3d S;
  S << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return S;
}

Eigen::Matrix3d SO3ExpEigen(const Eigen::Vector3d& omega) {
  const double theta2 = omega.squaredNorm();
  double A, B;
  if (theta2 < kTaylorTheta * kTaylorTheta) {
    A = 1.0 - theta2 / 6.0 + theta2 * theta2 / 120.0;
    B = 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0;
  } else {
    const double theta = std::sqrt(theta2);
    const double half_sin = std::sin(0.5 * theta);
    A = std::sin(theta) / theta;
    B = 2.0 * half_sin * half_sin / theta2;
  }
  const Eigen::Matrix3d K = HatEigen(omega);
  return Eigen::Matrix3d::Identity() + A * K + B * K * K;
}

Eigen::Vector3d SO3LogEigen(const Eigen::Matrix3d& R) {
  const Eigen::Vector3d w = 0.5 * Eigen::Vector3d(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  const double cos_theta = std::clamp(0.5 * (R.trace() - 1.0), -1.0, 1.0);
  const double sin2 = w.squaredNorm();
  const double sin_theta = std::sqrt(sin2);
  const double theta = std::atan2(sin_theta, cos_theta);
  if (cos_theta < -0.7) {
    // Near pi: axis from the symmetric part, (R + R^T)/2 - cos I = (1 - cos) a a^T; sign from w.
    const Eigen::Matrix3d aaT =
        (0.5 * (R + R.transpose()) - cos_theta * Eigen::Matrix3d::Identity()) / (1.0 - cos_theta);
    int k = 0;
    aaT.diagonal().maxCoeff(&k);
    Eigen::Vector3d axis = aaT.col(k);
    axis.normalize();
    if (axis.dot(w) < 0) axis = -axis;
    return theta * axis;
  }
  if (sin2 < kTaylorTheta * kTaylorTheta) {
    return (1.0 + sin2 / 6.0 + 3.0 * sin2 * sin2 / 40.0) * w;
  }
  return theta / sin_theta * w;
}

Eigen::Matrix3d EulerToRotationEigen(const Eigen::Vector3d& angles) {
  const double cx = std::cos(angles.x()), sx = std::sin(angles.x());
  const double cy = std::cos(angles.y()), sy = std::sin(angles.y());
  const double cz = std::cos(angles.z()), sz = std::sin(angles.z());
  Eigen::Matrix3d Rx, Ry, Rz;
  Rx << 1, 0, 0, 0, cx, -sx, 0, sx, cx;
  Ry << cy, 0, sy, 0, 1, 0, -sy, 0, cy;
  Rz << cz, -sz, 0, sz, cz, 0, 0, 0, 1;
  return Rx * Ry * Rz;
}

Eigen::Matrix4d SE3ExpEigen(const Vector6d& xi) {
  const Eigen::Vector3d rho = xi.head<3>();
  const Eigen::Vector3d omega = xi.tail<3>();
  const double theta2 = omega.squaredNorm();
  double B, C;
  if (theta2 < kTaylorTheta * kTaylorTheta) {
    B = 0.5 - theta2 / 24.0 + theta2 * theta2 / 720.0;
    C = 1.0 / 6.0 - theta2 / 120.0 + theta2 * theta2 / 5040.0;
  } else {
    const double theta = std::sqrt(theta2);
    const double half_sin = std::sin(0.5 * theta);
    B = 2.0 * half_sin * half_sin / theta2;
    C = (theta - std::sin(theta)) / (theta2 * theta);
  }
  const Eigen::Matrix3d K = HatEigen(omega);
  const Eigen::Matrix3d V = Eigen::Matrix3d::Identity() + B * K + C * K * K;
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = SO3ExpEigen(omega);
  T.topRightCorner<3, 1>() = V * rho;
  return T;
}

Vector6d SE3LogEigen(const Eigen::Matrix4d& T) {
  const Eigen::Vector3d omega = SO3LogEigen(T.topLeftCorner<3, 3>());
  const double theta2 = omega.squaredNorm();
  double D;
  if (theta2 < kTaylorTheta * kTaylorTheta) {
    D = 1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0;
  } else {
    const double theta = std::sqrt(theta2);
    const double half_sin = std::sin(0.5 * theta);
    D = (1.0 - theta * std::sin(theta) / (4.0 * half_sin * half_sin)) / theta2;
  }
  const Eigen::Matrix3d K = HatEigen(omega);
  const Eigen::Matrix3d V_inv = Eigen::Matrix3d::Identity() - 0.5 * K + D * K * K;
  Vector6d xi;
  xi.head<3>() = V_inv * T.topRightCorner<3, 1>();
  xi.tail<3>() = omega;
  return xi;
}

Eigen::Matrix4d SE3ComposeEigen(const Eigen::Matrix4d& T_a_b, const Eigen::Matrix4d& T_b_c) {
  return T_a_b * T_b_c;
}

Eigen::Matrix4d SE3InverseEigen(const Eigen::Matrix4d& T_a_b) {
  Eigen::Matrix4d T_b_a = Eigen::Matrix4d::Identity();
  const Eigen::Matrix3d R_t = T_a_b.topLeftCorner<3, 3>().transpose();
  T_b_a.topLeftCorner<3, 3>() = R_t;
  T_b_a.topRightCorner<3, 1>() = -R_t * T_a_b.topRightCorner<3, 1>();
  return T_b_a;
}

double RotationAngle(const Eigen::Matrix3d& R) {
  return std::acos(std::clamp(0.5 * (R.trace() - 1.0), -1.0, 1.0));
}

Eigen::Matrix3d ProjectToRotation(const Eigen::Matrix3d& M) {
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(M, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Matrix3d U = svd.matrixU();
  const Eigen::Matrix3d V = svd.matrixV();
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if ((U * V.transpose()).determinant() < 0) S(2, 2) = -1.0;
  return U * S * V.transpose();
}

double OrthonormalityError(const Eigen::Matrix3d& R) {
  return (R.transpose() * R - Eigen::Matrix3d::Identity()).norm();
}

}  // namespace rdvo::geometry
