#include "geometry/se3.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <random>

#include "geometry/gradcheck_test_util.h"
#include "geometry/se3_eigen.h"

namespace rdvo::geometry {
namespace {

constexpr double kPi = 3.14159265358979323846;
const auto kF64 = torch::TensorOptions().dtype(torch::kFloat64);

class Se3Test : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::set_num_threads(1);
    torch::manual_seed(7);
  }
};

double MaxAbs(const torch::Tensor& x) { return x.abs().max().item<double>(); }

// Random axis-angle vectors [n, 3] with the given angles.
torch::Tensor AxisAngles(const std::vector<double>& angles) {
  const int64_t n = static_cast<int64_t>(angles.size());
  torch::Tensor axis = torch::randn({n, 3}, kF64);
  axis = axis / axis.norm(2, -1, true);
  return axis * torch::tensor(angles, kF64).unsqueeze(-1);
}

std::vector<double> TestAngles() {
  std::vector<double> a = {0.0, 1e-9, 1e-7, 5e-7, 1e-5, 9e-5, 1.1e-4, 1e-3, 0.1, 0.5, 1.0, 2.0, 2.5, 3.0,
                           kPi - 1e-2, kPi - 1e-3, kPi - 1e-4, kPi - 1e-6, kPi - 1e-8};
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(0.0, kPi - 1e-3);
  for (int i = 0; i < 30; ++i) a.push_back(u(rng));
  return a;
}

Eigen::Matrix4d ToEigen4(const torch::Tensor& T) {
  Eigen::Matrix4d M;
  auto acc = T.to(torch::kFloat64).contiguous();
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = acc[r][c].item<double>();
  return M;
}

Eigen::Matrix3d ToEigen3(const torch::Tensor& R) {
  Eigen::Matrix3d M;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) M(r, c) = R[r][c].item<double>();
  return M;
}

TEST_F(Se3Test, HatVeeAndCrossProduct) {
  const torch::Tensor a = torch::randn({5, 3}, kF64);
  const torch::Tensor b = torch::randn({5, 3}, kF64);
  const torch::Tensor S = Hat(a);
  EXPECT_LT(MaxAbs(S + S.transpose(-1, -2)), 1e-15);
  EXPECT_LT(MaxAbs(torch::matmul(S, b.unsqueeze(-1)).squeeze(-1) - torch::cross(a, b, -1)), 1e-14);
  EXPECT_LT(MaxAbs(Vee(S) - a), 1e-15);
}

TEST_F(Se3Test, SO3ExpIsOrthonormalAndMatchesAngle) {
  const auto angles = TestAngles();
  const torch::Tensor omega = AxisAngles(angles);
  const torch::Tensor R = SO3Exp(omega);
  const torch::Tensor RtR = torch::matmul(R.transpose(-1, -2), R);
  EXPECT_LT(MaxAbs(RtR - torch::eye(3, kF64)), 1e-14);
  EXPECT_LT(MaxAbs(torch::linalg_det(R) - 1.0), 1e-14);
  // Rotation angle: (tr R - 1) / 2 = cos(theta); the axis is fixed: R omega = omega.
  const torch::Tensor cos_theta = (R.diagonal(0, -2, -1).sum(-1) - 1.0) / 2.0;
  EXPECT_LT(MaxAbs(cos_theta - torch::cos(torch::tensor(angles, kF64))), 1e-14);
  EXPECT_LT(MaxAbs(torch::matmul(R, omega.unsqueeze(-1)).squeeze(-1) - omega), 1e-14);
}

TEST_F(Se3Test, SO3LogExpRoundTrip) {
  const auto angles = TestAngles();
  const torch::Tensor omega = AxisAngles(angles);
  const torch::Tensor omega_back = SO3Log(SO3Exp(omega));
  // Near pi the angle is recovered to ~1e-8 (the conditioning limit is sqrt(eps) only for acos;
  // atan2 + the symmetric-part axis keep it far tighter).
  for (int64_t i = 0; i < omega.size(0); ++i) {
    const double err = MaxAbs(omega_back[i] - omega[i]);
    EXPECT_LT(err, 1e-9) << "theta = " << angles[i];
  }
  // Exactly pi: log is +-axis * pi; exp(log(R)) must still be R.
  const torch::Tensor R_pi = SO3Exp(AxisAngles({kPi, kPi, kPi}));
  const torch::Tensor log_pi = SO3Log(R_pi);
  EXPECT_NEAR(log_pi.norm(2, -1).max().item<double>(), kPi, 1e-12);
  EXPECT_LT(MaxAbs(SO3Exp(log_pi) - R_pi), 1e-12);
}

TEST_F(Se3Test, SE3ExpLogRoundTrip) {
  const auto angles = TestAngles();
  const int64_t n = static_cast<int64_t>(angles.size());
  const torch::Tensor xi = torch::cat({torch::randn({n, 3}, kF64) * 2.0, AxisAngles(angles)}, -1);
  const torch::Tensor T = SE3Exp(xi);
  const torch::Tensor xi_back = SE3Log(T);
  for (int64_t i = 0; i < n; ++i) EXPECT_LT(MaxAbs(xi_back[i] - xi[i]), 1e-8) << "theta = " << angles[i];
  // exp(log(T)) = T for random T (random rotation via exp, random translation).
  const torch::Tensor T2 = SE3FromRt(SO3Exp(AxisAngles(angles)), torch::randn({n, 3}, kF64) * 5.0);
  EXPECT_LT(MaxAbs(SE3Exp(SE3Log(T2)) - T2), 1e-9);
  // Translation of exp is V rho, not rho: for omega = (0, 0, pi/2), rho = (1, 0, 0):
  // V = I + (1-cos)/th^2 K + (th - sin)/th^3 K^2 -> t = (2/pi, 2/pi, 0).
  const torch::Tensor T3 = SE3Exp(torch::tensor({1.0, 0.0, 0.0, 0.0, 0.0, kPi / 2}, kF64));
  EXPECT_NEAR(T3[0][3].item<double>(), 2.0 / kPi, 1e-14);
  EXPECT_NEAR(T3[1][3].item<double>(), 2.0 / kPi, 1e-14);
  EXPECT_NEAR(T3[2][3].item<double>(), 0.0, 1e-14);
}

TEST_F(Se3Test, InverseComposeIdentity) {
  const int64_t n = 20;
  const torch::Tensor T = SE3Exp(torch::randn({n, 6}, kF64) * 1.5);
  const torch::Tensor I = SE3Identity({n}, kF64);
  EXPECT_EQ(I.sizes(), (std::vector<int64_t>{n, 4, 4}));
  EXPECT_LT(MaxAbs(SE3Compose(SE3Inverse(T), T) - I), 1e-14);
  EXPECT_LT(MaxAbs(SE3Compose(T, SE3Inverse(T)) - I), 1e-14);
  EXPECT_LT(MaxAbs(SE3Inverse(T) - torch::inverse(T)), 1e-12);
  // Compose matches the explicit 4x4 product element by element (Eigen), and broadcasts [n] x [1].
  const torch::Tensor U = SE3Exp(torch::randn({1, 6}, kF64));
  const torch::Tensor TU = SE3Compose(T, U);
  ASSERT_EQ(TU.sizes(), (std::vector<int64_t>{n, 4, 4}));
  for (int64_t i = 0; i < n; ++i) {
    const Eigen::Matrix4d expected = ToEigen4(T[i]) * ToEigen4(U[0]);
    EXPECT_LT((ToEigen4(TU[i]) - expected).cwiseAbs().maxCoeff(), 1e-13);
  }
  // Composing rotations about z adds the angles.
  const torch::Tensor Rz1 = SO3Exp(torch::tensor({0.0, 0.0, 0.3}, kF64));
  const torch::Tensor Rz2 = SO3Exp(torch::tensor({0.0, 0.0, 0.9}, kF64));
  const torch::Tensor T12 = SE3Compose(SE3FromRt(Rz1, torch::zeros({3}, kF64)), SE3FromRt(Rz2, torch::zeros({3}, kF64)));
  EXPECT_NEAR(SO3Log(SE3Rotation(T12))[2].item<double>(), 1.2, 1e-14);
}

TEST_F(Se3Test, FromRtRoundTrip) {
  const torch::Tensor R = SO3Exp(torch::randn({2, 3, 3}, kF64));
  const torch::Tensor t = torch::randn({2, 3, 3}, kF64);
  const torch::Tensor T = SE3FromRt(R, t);
  ASSERT_EQ(T.sizes(), (std::vector<int64_t>{2, 3, 4, 4}));
  EXPECT_EQ(MaxAbs(SE3Rotation(T) - R), 0.0);
  EXPECT_EQ(MaxAbs(SE3Translation(T) - t), 0.0);
  EXPECT_EQ(MaxAbs(T.select(-2, 3) - torch::tensor({0.0, 0.0, 0.0, 1.0}, kF64)), 0.0);
  // p_a = T_a_b p_b: a point at the origin of b lands at t.
  const torch::Tensor origin = torch::tensor({0.0, 0.0, 0.0, 1.0}, kF64).view({4, 1});
  EXPECT_LT(MaxAbs(torch::matmul(T, origin).squeeze(-1).narrow(-1, 0, 3) - t), 1e-15);
}

TEST_F(Se3Test, EulerMatchesAxisAngle) {
  for (double a : {-2.0, -0.4, 0.0, 1e-7, 0.3, 1.7}) {
    for (int axis = 0; axis < 3; ++axis) {
      torch::Tensor v = torch::zeros({3}, kF64);
      v[axis] = a;
      EXPECT_LT(MaxAbs(EulerToRotation(v) - SO3Exp(v)), 1e-15) << "axis " << axis << " angle " << a;
    }
  }
  // Composed: R = Rx(rx) Ry(ry) Rz(rz).
  const double rx = 0.3, ry = -0.7, rz = 1.1;
  const torch::Tensor expected = torch::matmul(torch::matmul(SO3Exp(torch::tensor({rx, 0.0, 0.0}, kF64)),
                                                             SO3Exp(torch::tensor({0.0, ry, 0.0}, kF64))),
                                               SO3Exp(torch::tensor({0.0, 0.0, rz}, kF64)));
  EXPECT_LT(MaxAbs(EulerToRotation(torch::tensor({rx, ry, rz}, kF64)) - expected), 1e-15);
  // Known entry: R[0][2] = sin(ry) for Rx Ry Rz.
  EXPECT_NEAR(EulerToRotation(torch::tensor({rx, ry, rz}, kF64))[0][2].item<double>(), std::sin(ry), 1e-15);
  // The equivalent axis-angle vector (via log) gives the same pose through PoseVecToMatrix.
  const torch::Tensor t = torch::tensor({0.5, -1.0, 2.0}, kF64);
  const torch::Tensor r_aa = SO3Log(expected);
  const torch::Tensor T_euler = PoseVecToMatrix(torch::cat({t, torch::tensor({rx, ry, rz}, kF64)}), RotationParam::kEuler);
  const torch::Tensor T_aa = PoseVecToMatrix(torch::cat({t, r_aa}), RotationParam::kAxisAngle);
  EXPECT_LT(MaxAbs(T_euler - T_aa), 1e-14);
  // The translation is used directly.
  EXPECT_EQ(MaxAbs(SE3Translation(T_euler) - t), 0.0);
}

TEST_F(Se3Test, ParseRotationParam) {
  EXPECT_EQ(ParseRotationParam("euler"), RotationParam::kEuler);
  EXPECT_EQ(ParseRotationParam("axis-angle"), RotationParam::kAxisAngle);
  EXPECT_EQ(ToString(ParseRotationParam(ToString(RotationParam::kAxisAngle))), "axis-angle");
  EXPECT_THROW(ParseRotationParam("quaternion"), std::invalid_argument);
}

TEST_F(Se3Test, Float32MatchesFloat64) {
  const torch::Tensor omega = AxisAngles({0.0, 1e-6, 1e-3, 5e-3, 0.02, 1.0, 3.0, kPi - 1e-4});
  const torch::Tensor R64 = SO3Exp(omega);
  const torch::Tensor R32 = SO3Exp(omega.to(torch::kFloat32));
  EXPECT_EQ(R32.scalar_type(), torch::kFloat32);
  EXPECT_LT(MaxAbs(R32.to(torch::kFloat64) - R64), 1e-6);
  const torch::Tensor xi = torch::cat({torch::randn({8, 3}, kF64), omega}, -1);
  EXPECT_LT(MaxAbs(SE3Exp(xi.to(torch::kFloat32)).to(torch::kFloat64) - SE3Exp(xi)), 2e-6);
  const torch::Tensor back = SO3Log(R32);
  EXPECT_EQ(back.scalar_type(), torch::kFloat32);
  // float32 rounding of R limits the log to ~1e-3 at pi - 1e-4 (sqrt(eps)-like), ~1e-6 elsewhere.
  EXPECT_LT(MaxAbs(back.narrow(0, 0, 7).to(torch::kFloat64) - omega.narrow(0, 0, 7)), 5e-6);
  EXPECT_THROW(SO3Exp(torch::zeros({3}, torch::kInt64)), c10::Error);
  EXPECT_THROW(SO3Exp(torch::zeros({4}, kF64)), c10::Error);
  EXPECT_THROW(SE3Inverse(torch::zeros({3, 3}, kF64)), c10::Error);
}

TEST_F(Se3Test, TorchMatchesEigen) {
  const auto angles = TestAngles();
  const int64_t n = static_cast<int64_t>(angles.size());
  const torch::Tensor omega = AxisAngles(angles);
  const torch::Tensor xi = torch::cat({torch::randn({n, 3}, kF64), omega}, -1);
  const torch::Tensor euler = torch::randn({n, 3}, kF64);
  const torch::Tensor T = SE3Exp(xi);
  const torch::Tensor T_inv = SE3Inverse(T);
  const torch::Tensor xi_log = SE3Log(T);
  const torch::Tensor R_euler = EulerToRotation(euler);
  for (int64_t i = 0; i < n; ++i) {
    Vector6d xi_e;
    for (int k = 0; k < 6; ++k) xi_e(k) = xi[i][k].item<double>();
    const Eigen::Vector3d w_e = xi_e.tail<3>();
    const Eigen::Vector3d eul(euler[i][0].item<double>(), euler[i][1].item<double>(), euler[i][2].item<double>());
    const Eigen::Matrix4d T_e = SE3ExpEigen(xi_e);
    EXPECT_LT((ToEigen4(T[i]) - T_e).cwiseAbs().maxCoeff(), 1e-13) << "theta " << angles[i];
    EXPECT_LT((ToEigen3(SO3Exp(omega[i])) - SO3ExpEigen(w_e)).cwiseAbs().maxCoeff(), 1e-14);
    EXPECT_LT((ToEigen4(T_inv[i]) - SE3InverseEigen(T_e)).cwiseAbs().maxCoeff(), 1e-13);
    const Vector6d log_e = SE3LogEigen(T_e);
    for (int k = 0; k < 6; ++k) EXPECT_NEAR(xi_log[i][k].item<double>(), log_e(k), 1e-9) << "theta " << angles[i];
    EXPECT_LT((log_e - xi_e).cwiseAbs().maxCoeff(), 1e-8) << "theta " << angles[i];
    EXPECT_LT((SO3LogEigen(SO3ExpEigen(w_e)) - w_e).cwiseAbs().maxCoeff(), 1e-9) << "theta " << angles[i];
    EXPECT_LT((ToEigen3(R_euler[i]) - EulerToRotationEigen(eul)).cwiseAbs().maxCoeff(), 1e-14);
    EXPECT_NEAR(RotationAngle(SO3ExpEigen(w_e)), angles[i], 1e-7);  // acos: ~sqrt(eps) near 0 and pi
    const Eigen::Matrix4d U = SE3ExpEigen(Vector6d::Constant(0.3));
    EXPECT_LT((SE3ComposeEigen(T_e, U) - T_e * U).cwiseAbs().maxCoeff(), 1e-15);
    EXPECT_LT((SE3ComposeEigen(SE3InverseEigen(T_e), T_e) - Eigen::Matrix4d::Identity()).cwiseAbs().maxCoeff(), 1e-14);
  }
  EXPECT_LT((HatEigen(Eigen::Vector3d(1, 2, 3)) * Eigen::Vector3d(4, 5, 6) -
             Eigen::Vector3d(1, 2, 3).cross(Eigen::Vector3d(4, 5, 6)))
                .norm(),
            1e-15);
}

TEST_F(Se3Test, ProjectToRotationAndOrthonormalityError) {
  const Eigen::Matrix3d R = SO3ExpEigen(Eigen::Vector3d(0.2, -0.5, 0.9));
  EXPECT_LT(OrthonormalityError(R), 1e-15);
  Eigen::Matrix3d M = R;
  M(0, 1) += 1e-3;
  EXPECT_GT(OrthonormalityError(M), 5e-4);
  const Eigen::Matrix3d P = ProjectToRotation(M);
  EXPECT_LT(OrthonormalityError(P), 1e-14);
  EXPECT_NEAR(P.determinant(), 1.0, 1e-14);
  EXPECT_LT((P - R).norm(), 1e-3);
  // A reflection is projected to a proper rotation.
  EXPECT_NEAR(ProjectToRotation(-Eigen::Matrix3d::Identity()).determinant(), 1.0, 1e-14);
  EXPECT_NEAR(RotationAngle(SO3ExpEigen(Eigen::Vector3d(0, 0, 2.0))), 2.0, 1e-14);
}

// --- gradients (float64 finite differences vs autograd) ---

TEST_F(Se3Test, GradcheckSO3Exp) {
  using testing::Gradcheck;
  // Generic, tiny (Taylor branch) and exactly-zero rotations.
  for (const torch::Tensor& w : {torch::tensor({0.3, -0.8, 0.5}, kF64), torch::tensor({2e-5, -1e-5, 3e-5}, kF64),
                                  torch::zeros({3}, kF64), torch::tensor({0.0, 0.0, 3.0}, kF64)}) {
    testing::GradcheckStats stats;
    EXPECT_TRUE(Gradcheck([](const std::vector<torch::Tensor>& x) { return SO3Exp(x[0]); }, {w}, {}, &stats))
        << w;
    EXPECT_GT(stats.max_abs_entry, 0.1);  // the Jacobian is non-trivial (|dR/dw| ~ 1)
  }
}

TEST_F(Se3Test, GradcheckSE3Exp) {
  using testing::Gradcheck;
  for (const torch::Tensor& xi : {torch::tensor({0.4, -1.2, 2.0, 0.3, -0.8, 0.5}, kF64),
                                   torch::tensor({0.4, -1.2, 2.0, 1e-6, 2e-6, -1e-6}, kF64),
                                   torch::tensor({1.0, 0.5, -0.3, 0.0, 0.0, 0.0}, kF64)}) {
    EXPECT_TRUE(Gradcheck([](const std::vector<torch::Tensor>& x) { return SE3Exp(x[0]); }, {xi})) << xi;
  }
}

TEST_F(Se3Test, GradcheckEulerAndPoseVec) {
  using testing::Gradcheck;
  const torch::Tensor angles = torch::tensor({{0.3, -0.7, 1.1}, {1e-7, 0.0, -2.0}}, kF64);
  EXPECT_TRUE(Gradcheck([](const std::vector<torch::Tensor>& x) { return EulerToRotation(x[0]); }, {angles}));
  const torch::Tensor vec = torch::tensor({{0.1, -0.2, 0.9, 0.05, -0.02, 0.01}, {0.0, 0.0, 0.0, 0.0, 0.0, 0.0}}, kF64);
  for (RotationParam p : {RotationParam::kEuler, RotationParam::kAxisAngle}) {
    EXPECT_TRUE(Gradcheck([p](const std::vector<torch::Tensor>& x) { return PoseVecToMatrix(x[0], p); }, {vec}))
        << ToString(p);
  }
}

TEST_F(Se3Test, GradcheckSO3LogAndSE3Log) {
  using testing::Gradcheck;
  const torch::Tensor R = SO3Exp(torch::tensor({{0.3, -0.8, 0.5}, {1.0, 1.0, -0.5}}, kF64));
  EXPECT_TRUE(Gradcheck([](const std::vector<torch::Tensor>& x) { return SO3Log(x[0]); }, {R}));
  const torch::Tensor T = SE3Exp(torch::tensor({0.4, -1.2, 2.0, 0.3, -0.8, 0.5}, kF64));
  EXPECT_TRUE(Gradcheck([](const std::vector<torch::Tensor>& x) { return SE3Log(x[0]); }, {T}));
}

TEST(PoseVec, MatrixToPoseVecInvertsPoseVecToMatrix) {
  torch::manual_seed(3);
  const torch::Tensor v = torch::cat({torch::randn({64, 3}, torch::kFloat64) * 2.0,
                                      (torch::rand({64, 3}, torch::kFloat64) - 0.5) * 2.4},
                                     1);  // angles in (-1.2, 1.2) rad: inside the Euler chart
  for (const auto param : {RotationParam::kEuler, RotationParam::kAxisAngle}) {
    const torch::Tensor back = MatrixToPoseVec(PoseVecToMatrix(v, param), param);
    EXPECT_LT((back - v).abs().max().item<double>(), 1e-12) << ToString(param);
  }
  // Independent check of the Euler convention: R = Rx(a) Ry(b) Rz(c) -> R02 = sin(b).
  const torch::Tensor T = PoseVecToMatrix(torch::tensor({{0.0, 0.0, 0.0, 0.3, -0.2, 0.7}}, torch::kFloat64),
                                          RotationParam::kEuler);
  EXPECT_NEAR(T[0][0][2].item<double>(), std::sin(-0.2), 1e-15);
}

}  // namespace
}  // namespace rdvo::geometry
