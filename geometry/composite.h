// Composite poses and the decayed view weights of the multi-view reprojection loss.
#pragma once

#include <torch/types.h>

#include <string>

namespace rdvo::geometry {

// P_rel [B, N, 4, 4] with P_rel[:, t] = P_{t->t-1} (= T_{t-1}_{t}) for t >= 1; P_rel[:, 0] is ignored.
// Returns [B, N, N, 4, 4] with out[:, t, i] = P_{t->i}: for i < t, P_{i+1->i} ... P_{t->t-1};
// identity on the diagonal; for i > t, P_{t->i} = P_{i->t}^{-1}. Built with one cumulative product
// (N - 1 matrix products) plus batched inverses, not one chain per pair.
torch::Tensor CompositePoses(const torch::Tensor& P_rel);

enum class ViewWeightScheme {
  kPaper,     // lambda(delta) = 1 / (2^delta - 1)
  kOfficial,  // lambda(delta) = 1 / (10 * 2^(delta - 1))  (the released code)
};
ViewWeightScheme ParseViewWeightScheme(const std::string& name);  // "paper" | "official"
// lambda(delta) for delta >= 1; delta == 0 returns self_weight.
double ViewWeight(int delta, ViewWeightScheme scheme, double self_weight = 0.0);
// [N, N] matrix W[t, i] = ViewWeight(|t - i|) (double on CPU).
torch::Tensor ViewWeightMatrix(int64_t n, ViewWeightScheme scheme, double self_weight = 0.0);

}  // namespace rdvo::geometry
