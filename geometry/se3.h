// SO(3)/SE(3) in LibTorch: batched ([..., 3], [..., 4, 4]), differentiable, float32 and float64.
//
// Conventions (see README "Conventions"):
//  - T_a_b maps a point expressed in frame b into frame a: p_a = T_a_b * p_b.
//  - A twist xi = [rho(3), omega(3)]; SE3Exp(xi) = [[SO3Exp(omega), V(omega) rho], [0, 1]].
//  - The network's 6-vector pose is [t(3), r(3)]: the translation is used directly (not V * rho), and r
//    is either Euler angles with R = Rx(rx) * Ry(ry) * Rz(rz) (the released code's convention, default)
//    or an axis-angle vector.
#pragma once

#include <torch/types.h>

#include <string>

namespace rdvo::geometry {

enum class RotationParam { kEuler, kAxisAngle };
RotationParam ParseRotationParam(const std::string& name);  // "euler" | "axis-angle"
std::string ToString(RotationParam p);

// [..., 3] -> [..., 3, 3] skew-symmetric matrix.
torch::Tensor Hat(const torch::Tensor& v);
// [..., 3, 3] -> [..., 3]; inverse of Hat (reads the antisymmetric part).
torch::Tensor Vee(const torch::Tensor& S);

// Axis-angle [..., 3] -> rotation [..., 3, 3] (Rodrigues; the theta-dependent coefficients are evaluated
// in float64 for both dtypes, with a Taylor expansion below |theta| < 1e-4, so the gradient is exact at 0).
torch::Tensor SO3Exp(const torch::Tensor& omega);
// Rotation [..., 3, 3] -> axis-angle [..., 3], |theta| in [0, pi]; correct near 0 (Taylor) and near
// pi (axis from the symmetric part).
torch::Tensor SO3Log(const torch::Tensor& R);
// Euler angles [..., 3] = (rx, ry, rz) -> R = Rx(rx) Ry(ry) Rz(rz).
torch::Tensor EulerToRotation(const torch::Tensor& angles);

// Twist [..., 6] = [rho, omega] -> T [..., 4, 4].
torch::Tensor SE3Exp(const torch::Tensor& xi);
// T [..., 4, 4] -> twist [..., 6].
torch::Tensor SE3Log(const torch::Tensor& T);

// T_a_c = T_a_b * T_b_c (broadcasting batch dims).
torch::Tensor SE3Compose(const torch::Tensor& T_a_b, const torch::Tensor& T_b_c);
// T_b_a from T_a_b (uses R^T, not a general matrix inverse).
torch::Tensor SE3Inverse(const torch::Tensor& T_a_b);
// [..., 3, 3] and [..., 3] -> [..., 4, 4].
torch::Tensor SE3FromRt(const torch::Tensor& R, const torch::Tensor& t);
torch::Tensor SE3Rotation(const torch::Tensor& T);     // [..., 3, 3]
torch::Tensor SE3Translation(const torch::Tensor& T);  // [..., 3]
// Identity [..., 4, 4] with the given batch shape.
torch::Tensor SE3Identity(at::IntArrayRef batch_shape, const torch::TensorOptions& options);

// Network pose vector [..., 6] = [t, r] -> T [..., 4, 4] (see the header comment).
torch::Tensor PoseVecToMatrix(const torch::Tensor& pose_vec, RotationParam param);
// Inverse of PoseVecToMatrix: T [..., 4, 4] -> [t, r] [..., 6]. Euler: ry = asin(R02) (clamped),
// rx = atan2(-R12, R22), rz = atan2(-R01, R00) (unique for |ry| < pi/2); axis-angle: SO3Log.
torch::Tensor MatrixToPoseVec(const torch::Tensor& T, RotationParam param);

}  // namespace rdvo::geometry
