#include "geometry/composite.h"

#include "geometry/se3.h"

#include <cmath>
#include <stdexcept>
#include <vector>

namespace rdvo::geometry {

torch::Tensor CompositePoses(const torch::Tensor& P_rel) {
  TORCH_CHECK(P_rel.defined() && P_rel.dim() == 4 && P_rel.size(2) == 4 && P_rel.size(3) == 4,
              "CompositePoses: expected P_rel [B, N, 4, 4], got ", P_rel.defined() ? P_rel.sizes() : at::IntArrayRef{});
  TORCH_CHECK(P_rel.scalar_type() == torch::kFloat32 || P_rel.scalar_type() == torch::kFloat64,
              "CompositePoses: expected float32 or float64, got ", P_rel.scalar_type());
  const int64_t B = P_rel.size(0), N = P_rel.size(1);
  TORCH_CHECK(N >= 1, "CompositePoses: need at least one frame");
  // C_t = P_{1->0} ... P_{t->t-1} = T_0_t (cumulative product, C_0 = I).
  std::vector<torch::Tensor> chain;
  chain.reserve(N);
  chain.push_back(SE3Identity({B}, P_rel.options()));
  for (int64_t t = 1; t < N; ++t) chain.push_back(torch::matmul(chain.back(), P_rel.select(1, t)));
  const torch::Tensor C = torch::stack(chain, 1);        // [B, N, 4, 4], T_0_t
  const torch::Tensor C_inv = SE3Inverse(C);             // T_t_0
  // out[:, t, i] = P_{t->i} = T_i_t = T_i_0 T_0_t = C_i^-1 C_t.
  torch::Tensor out = torch::matmul(C_inv.unsqueeze(1), C.unsqueeze(2));  // [B, N(t), N(i), 4, 4]
  // Exact identity on the diagonal (instead of C_t^-1 C_t up to rounding).
  const torch::Tensor diag = torch::eye(N, P_rel.options().dtype(torch::kBool)).view({1, N, N, 1, 1});
  return torch::where(diag, torch::eye(4, P_rel.options()).view({1, 1, 1, 4, 4}), out);
}

ViewWeightScheme ParseViewWeightScheme(const std::string& name) {
  if (name == "paper") return ViewWeightScheme::kPaper;
  if (name == "official") return ViewWeightScheme::kOfficial;
  throw std::invalid_argument("unknown view weight scheme '" + name + "' (expected 'paper' or 'official')");
}

double ViewWeight(int delta, ViewWeightScheme scheme, double self_weight) {
  if (delta < 0) throw std::invalid_argument("ViewWeight: frame distance must be >= 0, got " + std::to_string(delta));
  if (delta == 0) return self_weight;
  switch (scheme) {
    case ViewWeightScheme::kPaper:
      return 1.0 / (std::ldexp(1.0, delta) - 1.0);
    case ViewWeightScheme::kOfficial:
      return 1.0 / (10.0 * std::ldexp(1.0, delta - 1));
  }
  throw std::invalid_argument("ViewWeight: invalid scheme");
}

torch::Tensor ViewWeightMatrix(int64_t n, ViewWeightScheme scheme, double self_weight) {
  TORCH_CHECK(n >= 1, "ViewWeightMatrix: n must be >= 1, got ", n);
  torch::Tensor W = torch::empty({n, n}, torch::kFloat64);
  auto acc = W.accessor<double, 2>();
  for (int64_t t = 0; t < n; ++t)
    for (int64_t i = 0; i < n; ++i) acc[t][i] = ViewWeight(static_cast<int>(std::abs(t - i)), scheme, self_weight);
  return W;
}

}  // namespace rdvo::geometry
