// Double-precision Eigen versions of the SE(3) functions, for preprocessing and evaluation (no torch).
// Same conventions as se3.h; se3_test.cc checks both implementations against each other.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace rdvo::geometry {

using Vector6d = Eigen::Matrix<double, 6, 1>;

Eigen::Matrix3d HatEigen(const Eigen::Vector3d& v);
Eigen::Matrix3d SO3ExpEigen(const Eigen::Vector3d& omega);
Eigen::Vector3d SO3LogEigen(const Eigen::Matrix3d& R);
Eigen::Matrix3d EulerToRotationEigen(const Eigen::Vector3d& angles);  // Rx * Ry * Rz
Eigen::Matrix4d SE3ExpEigen(const Vector6d& xi);  // xi = [rho, omega]
Vector6d SE3LogEigen(const Eigen::Matrix4d& T);
Eigen::Matrix4d SE3ComposeEigen(const Eigen::Matrix4d& T_a_b, const Eigen::Matrix4d& T_b_c);
Eigen::Matrix4d SE3InverseEigen(const Eigen::Matrix4d& T_a_b);
// Rotation angle of R in [0, pi] (acos of clamped (tr(R) - 1) / 2, as the KITTI devkit).
double RotationAngle(const Eigen::Matrix3d& R);
// Closest rotation (SVD projection) and the orthonormality error ||R^T R - I||_F.
Eigen::Matrix3d ProjectToRotation(const Eigen::Matrix3d& M);
double OrthonormalityError(const Eigen::Matrix3d& R);

}  // namespace rdvo::geometry
