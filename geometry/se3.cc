#include "geometry/se3.h"

#include <cmath>
#include <stdexcept>
#include <vector>

namespace rdvo::geometry {
namespace {

// Below this |theta| the trigonometric coefficients use their Taylor series. The coefficients are
// evaluated in float64 (see CoefficientTensor), so one threshold serves both dtypes: at 1e-4 the
// truncated terms are O(theta^6) ~ 1e-24.
constexpr double kTaylorTheta = 1e-4;

void CheckFloating(const torch::Tensor& x, const char* what) {
  TORCH_CHECK(x.defined(), what, ": undefined tensor");
  TORCH_CHECK(x.scalar_type() == torch::kFloat32 || x.scalar_type() == torch::kFloat64, what,
              ": expected float32 or float64, got ", x.scalar_type());
}

void CheckLastDim(const torch::Tensor& x, int64_t n, const char* what) {
  CheckFloating(x, what);
  TORCH_CHECK(x.dim() >= 1 && x.size(-1) == n, what, ": expected shape [..., ", n, "], got ", x.sizes());
}

void CheckMatrix(const torch::Tensor& x, int64_t n, const char* what) {
  CheckFloating(x, what);
  TORCH_CHECK(x.dim() >= 2 && x.size(-1) == n && x.size(-2) == n, what, ": expected shape [..., ", n, ", ", n,
              "], got ", x.sizes());
}

torch::Tensor Eye3Like(const torch::Tensor& x) {
  return torch::eye(3, x.options());
}

// theta^2 -> (theta^2 safe for sqrt, small mask). The safe value is 1 where the Taylor branch is used
// so that neither the forward nor the backward pass of the unused branch produces inf/NaN.
struct ThetaSq {
  torch::Tensor theta2;  // float64
  torch::Tensor small;   // bool
  torch::Tensor theta;   // float64, sqrt of the safe theta^2
};

ThetaSq MakeThetaSq(const torch::Tensor& omega) {
  const torch::Tensor w = omega.to(torch::kFloat64);
  ThetaSq out;
  out.theta2 = (w * w).sum(-1);
  out.small = out.theta2 < kTaylorTheta * kTaylorTheta;
  out.theta = torch::sqrt(torch::where(out.small, torch::ones_like(out.theta2), out.theta2));
  return out;
}

// sin(theta)/theta, (1-cos theta)/theta^2, (theta - sin theta)/theta^3 in float64.
torch::Tensor CoefA(const ThetaSq& s) {
  const torch::Tensor t2 = s.theta2;
  const torch::Tensor taylor = 1.0 - t2 / 6.0 + t2 * t2 / 120.0;
  return torch::where(s.small, taylor, torch::sin(s.theta) / s.theta);
}
torch::Tensor CoefB(const ThetaSq& s) {
  const torch::Tensor t2 = s.theta2;
  const torch::Tensor taylor = 0.5 - t2 / 24.0 + t2 * t2 / 720.0;
  const torch::Tensor half_sin = torch::sin(0.5 * s.theta);
  return torch::where(s.small, taylor, 2.0 * half_sin * half_sin / (s.theta * s.theta));
}
torch::Tensor CoefC(const ThetaSq& s) {
  const torch::Tensor t2 = s.theta2;
  const torch::Tensor taylor = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0;
  return torch::where(s.small, taylor, (s.theta - torch::sin(s.theta)) / (s.theta * s.theta * s.theta));
}

// [..., ] coefficient -> [..., 1, 1] in the dtype of like.
torch::Tensor AsMatrixScale(const torch::Tensor& c, const torch::Tensor& like) {
  return c.to(like.scalar_type()).unsqueeze(-1).unsqueeze(-1);
}

torch::Tensor SingleAxisRotation(const torch::Tensor& angle, int axis) {
  const torch::Tensor c = torch::cos(angle);
  const torch::Tensor s = torch::sin(angle);
  const torch::Tensor one = torch::ones_like(angle);
  const torch::Tensor zero = torch::zeros_like(angle);
  std::vector<torch::Tensor> e;
  switch (axis) {
    case 0:  // Rx
      e = {one, zero, zero, zero, c, -s, zero, s, c};
      break;
    case 1:  // Ry
      e = {c, zero, s, zero, one, zero, -s, zero, c};
      break;
    default:  // Rz
      e = {c, -s, zero, s, c, zero, zero, zero, one};
      break;
  }
  auto sizes = angle.sizes().vec();
  sizes.push_back(3);
  sizes.push_back(3);
  return torch::stack(e, -1).view(sizes);
}

}  // namespace

RotationParam ParseRotationParam(const std::string& name) {
  if (name == "euler") return RotationParam::kEuler;
  if (name == "axis-angle" || name == "axisangle" || name == "axis_angle") return RotationParam::kAxisAngle;
  throw std::invalid_argument("unknown rotation parameterisation '" + name + "' (expected 'euler' or 'axis-angle')");
}

std::string ToString(RotationParam p) {
  switch (p) {
    case RotationParam::kEuler:
      return "euler";
    case RotationParam::kAxisAngle:
      return "axis-angle";
  }
  throw std::invalid_argument("invalid RotationParam value");
}

torch::Tensor Hat(const torch::Tensor& v) {
  CheckLastDim(v, 3, "Hat");
  const torch::Tensor x = v.select(-1, 0), y = v.select(-1, 1), z = v.select(-1, 2);
  const torch::Tensor o = torch::zeros_like(x);
  auto sizes = v.sizes().vec();
  sizes.back() = 3;
  sizes.push_back(3);
  return torch::stack({o, -z, y, z, o, -x, -y, x, o}, -1).view(sizes);
}

torch::Tensor Vee(const torch::Tensor& S) {
  CheckMatrix(S, 3, "Vee");
  // Antisymmetric part: 0.5 * (S - S^T).
  const torch::Tensor x = 0.5 * (S.select(-2, 2).select(-1, 1) - S.select(-2, 1).select(-1, 2));
  const torch::Tensor y = 0.5 * (S.select(-2, 0).select(-1, 2) - S.select(-2, 2).select(-1, 0));
  const torch::Tensor z = 0.5 * (S.select(-2, 1).select(-1, 0) - S.select(-2, 0).select(-1, 1));
  return torch::stack({x, y, z}, -1);
}

torch::Tensor SO3Exp(const torch::Tensor& omega) {
  CheckLastDim(omega, 3, "SO3Exp");
  const ThetaSq s = MakeThetaSq(omega);
  const torch::Tensor K = Hat(omega);
  return Eye3Like(omega) + AsMatrixScale(CoefA(s), omega) * K + AsMatrixScale(CoefB(s), omega) * torch::matmul(K, K);
}

torch::Tensor SO3Log(const torch::Tensor& R_in) {
  CheckMatrix(R_in, 3, "SO3Log");
  const torch::Tensor R = R_in.to(torch::kFloat64);
  const torch::Tensor w = Vee(R);  // = sin(theta) * axis
  const torch::Tensor cos_theta = ((R.diagonal(0, -2, -1).sum(-1) - 1.0) * 0.5).clamp(-1.0, 1.0);
  const torch::Tensor sin2 = (w * w).sum(-1);
  // The Taylor branch is for theta near 0 only (sin(theta) is also small near pi).
  const torch::Tensor small = (sin2 < kTaylorTheta * kTaylorTheta).logical_and(cos_theta > 0);
  const torch::Tensor sin_theta = torch::sqrt(torch::where(small, torch::ones_like(sin2), sin2.clamp_min(1e-300)));
  const torch::Tensor theta = torch::atan2(torch::where(small, torch::zeros_like(sin2), sin_theta), cos_theta);

  // Generic: omega = theta / sin(theta) * w. Near 0: theta / sin(theta) = asin(s)/s = 1 + s^2/6 + 3 s^4/40.
  const torch::Tensor factor_small = 1.0 + sin2 / 6.0 + 3.0 * sin2 * sin2 / 40.0;
  const torch::Tensor factor = torch::where(small, factor_small, theta / sin_theta);
  const torch::Tensor omega_generic = factor.unsqueeze(-1) * w;

  // Near pi: the antisymmetric part vanishes; the axis comes from the symmetric part,
  // (R + R^T)/2 - cos(theta) I = (1 - cos(theta)) a a^T, with the sign of a fixed by w.
  const torch::Tensor near_pi = cos_theta < -0.7;
  const torch::Tensor one_minus_cos = torch::where(near_pi, 1.0 - cos_theta, torch::ones_like(cos_theta));
  const torch::Tensor sym = 0.5 * (R + R.transpose(-1, -2)) - cos_theta.unsqueeze(-1).unsqueeze(-1) * Eye3Like(R);
  const torch::Tensor aaT = sym / one_minus_cos.unsqueeze(-1).unsqueeze(-1);
  const torch::Tensor diag = aaT.diagonal(0, -2, -1);
  const torch::Tensor k = diag.argmax(-1, /*keepdim=*/true);  // [..., 1]
  // Column k of a a^T is a_k * a.
  auto col_index_sizes = aaT.sizes().vec();
  col_index_sizes.back() = 1;
  const torch::Tensor col =
      aaT.gather(-1, k.unsqueeze(-2).expand(col_index_sizes)).squeeze(-1);  // [..., 3] = a_k a
  const torch::Tensor col_norm2 = (col * col).sum(-1, /*keepdim=*/true);
  const torch::Tensor axis_unsigned =
      col / torch::sqrt(torch::where(col_norm2 > 1e-30, col_norm2, torch::ones_like(col_norm2)));
  const torch::Tensor sign = torch::where((axis_unsigned * w).sum(-1, true) < 0, -torch::ones_like(col_norm2),
                                          torch::ones_like(col_norm2));
  const torch::Tensor omega_pi = sign * axis_unsigned * theta.unsqueeze(-1);

  const torch::Tensor omega = torch::where(near_pi.unsqueeze(-1), omega_pi, omega_generic);
  return omega.to(R_in.scalar_type());
}

torch::Tensor EulerToRotation(const torch::Tensor& angles) {
  CheckLastDim(angles, 3, "EulerToRotation");
  const torch::Tensor Rx = SingleAxisRotation(angles.select(-1, 0), 0);
  const torch::Tensor Ry = SingleAxisRotation(angles.select(-1, 1), 1);
  const torch::Tensor Rz = SingleAxisRotation(angles.select(-1, 2), 2);
  return torch::matmul(torch::matmul(Rx, Ry), Rz);
}

torch::Tensor SE3Exp(const torch::Tensor& xi) {
  CheckLastDim(xi, 6, "SE3Exp");
  const torch::Tensor rho = xi.narrow(-1, 0, 3);
  const torch::Tensor omega = xi.narrow(-1, 3, 3);
  const ThetaSq s = MakeThetaSq(omega);
  const torch::Tensor K = Hat(omega);
  const torch::Tensor K2 = torch::matmul(K, K);
  const torch::Tensor I = Eye3Like(xi);
  const torch::Tensor R = I + AsMatrixScale(CoefA(s), xi) * K + AsMatrixScale(CoefB(s), xi) * K2;
  const torch::Tensor V = I + AsMatrixScale(CoefB(s), xi) * K + AsMatrixScale(CoefC(s), xi) * K2;
  const torch::Tensor t = torch::matmul(V, rho.unsqueeze(-1)).squeeze(-1);
  return SE3FromRt(R, t);
}

torch::Tensor SE3Log(const torch::Tensor& T) {
  CheckMatrix(T, 4, "SE3Log");
  const torch::Tensor R = SE3Rotation(T);
  const torch::Tensor t = SE3Translation(T);
  const torch::Tensor omega = SO3Log(R);
  const torch::Tensor omega64 = omega.to(torch::kFloat64);
  const torch::Tensor theta2 = (omega64 * omega64).sum(-1);
  const torch::Tensor small = theta2 < kTaylorTheta * kTaylorTheta;
  const torch::Tensor theta = torch::sqrt(torch::where(small, torch::ones_like(theta2), theta2));
  // V^-1 = I - K/2 + D K^2, D = (1 - theta sin(theta) / (2 (1 - cos(theta)))) / theta^2.
  // 1 - cos(theta) = 2 sin^2(theta/2) avoids the cancellation.
  const torch::Tensor half_sin = torch::sin(0.5 * theta);
  const torch::Tensor D_generic = (1.0 - theta * torch::sin(theta) / (4.0 * half_sin * half_sin)) / (theta * theta);
  const torch::Tensor D_taylor = 1.0 / 12.0 + theta2 / 720.0 + theta2 * theta2 / 30240.0;
  const torch::Tensor D = torch::where(small, D_taylor, D_generic);
  const torch::Tensor K = Hat(omega);
  const torch::Tensor V_inv = Eye3Like(T) - 0.5 * K + AsMatrixScale(D, T) * torch::matmul(K, K);
  const torch::Tensor rho = torch::matmul(V_inv, t.unsqueeze(-1)).squeeze(-1);
  return torch::cat({rho, omega}, -1);
}

torch::Tensor SE3Compose(const torch::Tensor& T_a_b, const torch::Tensor& T_b_c) {
  CheckMatrix(T_a_b, 4, "SE3Compose(T_a_b)");
  CheckMatrix(T_b_c, 4, "SE3Compose(T_b_c)");
  TORCH_CHECK(T_a_b.scalar_type() == T_b_c.scalar_type(), "SE3Compose: dtype mismatch ", T_a_b.scalar_type(), " vs ",
              T_b_c.scalar_type());
  return torch::matmul(T_a_b, T_b_c);
}

torch::Tensor SE3Inverse(const torch::Tensor& T_a_b) {
  CheckMatrix(T_a_b, 4, "SE3Inverse");
  const torch::Tensor R_t = SE3Rotation(T_a_b).transpose(-1, -2);
  const torch::Tensor t = SE3Translation(T_a_b);
  return SE3FromRt(R_t, -torch::matmul(R_t, t.unsqueeze(-1)).squeeze(-1));
}

torch::Tensor SE3FromRt(const torch::Tensor& R, const torch::Tensor& t) {
  CheckMatrix(R, 3, "SE3FromRt(R)");
  CheckLastDim(t, 3, "SE3FromRt(t)");
  TORCH_CHECK(R.scalar_type() == t.scalar_type(), "SE3FromRt: dtype mismatch ", R.scalar_type(), " vs ",
              t.scalar_type());
  TORCH_CHECK(R.sizes().slice(0, R.dim() - 2) == t.sizes().slice(0, t.dim() - 1),
              "SE3FromRt: batch shapes differ: R ", R.sizes(), ", t ", t.sizes());
  const torch::Tensor top = torch::cat({R, t.unsqueeze(-1)}, -1);  // [..., 3, 4]
  auto bottom_sizes = top.sizes().vec();
  bottom_sizes[bottom_sizes.size() - 2] = 1;
  torch::Tensor bottom = torch::zeros(bottom_sizes, R.options());
  bottom.select(-1, 3).fill_(1.0);
  return torch::cat({top, bottom}, -2);
}

torch::Tensor SE3Rotation(const torch::Tensor& T) {
  CheckMatrix(T, 4, "SE3Rotation");
  return T.narrow(-2, 0, 3).narrow(-1, 0, 3);
}

torch::Tensor SE3Translation(const torch::Tensor& T) {
  CheckMatrix(T, 4, "SE3Translation");
  return T.narrow(-2, 0, 3).select(-1, 3);
}

torch::Tensor SE3Identity(at::IntArrayRef batch_shape, const torch::TensorOptions& options) {
  auto sizes = batch_shape.vec();
  sizes.push_back(4);
  sizes.push_back(4);
  return torch::eye(4, options).expand(sizes).clone();
}

torch::Tensor PoseVecToMatrix(const torch::Tensor& pose_vec, RotationParam param) {
  CheckLastDim(pose_vec, 6, "PoseVecToMatrix");
  const torch::Tensor t = pose_vec.narrow(-1, 0, 3);
  const torch::Tensor r = pose_vec.narrow(-1, 3, 3);
  const torch::Tensor R = param == RotationParam::kEuler ? EulerToRotation(r) : SO3Exp(r);
  return SE3FromRt(R, t);
}

torch::Tensor MatrixToPoseVec(const torch::Tensor& T, RotationParam param) {
  CheckMatrix(T, 4, "MatrixToPoseVec");
  const torch::Tensor R = SE3Rotation(T);
  torch::Tensor r;
  if (param == RotationParam::kEuler) {
    auto at = [&](int i, int j) { return R.select(-2, i).select(-1, j); };
    const torch::Tensor ry = torch::asin(at(0, 2).clamp(-1.0, 1.0));
    const torch::Tensor rx = torch::atan2(-at(1, 2), at(2, 2));
    const torch::Tensor rz = torch::atan2(-at(0, 1), at(0, 0));
    r = torch::stack({rx, ry, rz}, -1);
  } else {
    r = SO3Log(R);
  }
  return torch::cat({SE3Translation(T), r}, -1);
}

}  // namespace rdvo::geometry
