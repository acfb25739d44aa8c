// Test-only finite-difference gradient checker (LibTorch C++ has no torch.autograd.gradcheck).
//
// Gradcheck(f, inputs) compares the full Jacobian d f(inputs) / d inputs computed by autograd (one
// backward pass per output element) with central differences (two forward passes per input element)
// in float64. Keep the inputs and outputs small: cost is O(numel(out) + numel(in)) passes.
#pragma once

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <functional>
#include <sstream>
#include <vector>

namespace rdvo::geometry::testing {

using TensorFn = std::function<torch::Tensor(const std::vector<torch::Tensor>&)>;

struct GradcheckOptions {
  double eps = 1e-6;   // central-difference step
  double atol = 1e-7;  // |autograd - numeric| <= atol + rtol * |numeric|
  double rtol = 1e-5;
};

struct GradcheckStats {
  double max_abs_error = 0;   // over all Jacobian entries
  double max_abs_entry = 0;   // max |J| (guards against checking an all-zero Jacobian)
  int64_t entries = 0;
};

// Returns success iff every Jacobian entry of f w.r.t. every input agrees. Inputs must be float64.
inline ::testing::AssertionResult Gradcheck(const TensorFn& f, const std::vector<torch::Tensor>& inputs,
                                            const GradcheckOptions& opt = {}, GradcheckStats* stats_out = nullptr) {
  std::vector<torch::Tensor> x;
  for (const auto& in : inputs) {
    if (in.scalar_type() != torch::kFloat64) return ::testing::AssertionFailure() << "Gradcheck needs float64 inputs";
    x.push_back(in.detach().clone().contiguous().set_requires_grad(true));
  }
  const torch::Tensor y = f(x).reshape({-1});
  const int64_t n_out = y.numel();
  // Analytic Jacobian, one row per output element.
  std::vector<torch::Tensor> J_ana;  // per input: [n_out, numel]
  for (const auto& xi : x) J_ana.push_back(torch::zeros({n_out, xi.numel()}, torch::kFloat64));
  for (int64_t o = 0; o < n_out; ++o) {
    if (!y.requires_grad()) break;  // output independent of the inputs: analytic Jacobian is zero
    torch::Tensor go = torch::zeros_like(y);
    go[o] = 1.0;
    const auto grads = torch::autograd::grad({y}, x, {go}, /*retain_graph=*/true, /*create_graph=*/false,
                                             /*allow_unused=*/true);
    for (size_t k = 0; k < x.size(); ++k)
      if (grads[k].defined()) J_ana[k][o] = grads[k].reshape({-1});
  }
  GradcheckStats stats;
  torch::NoGradGuard no_grad;
  for (size_t k = 0; k < x.size(); ++k) {
    std::vector<torch::Tensor> xp;
    for (const auto& xi : x) xp.push_back(xi.detach().clone());
    torch::Tensor flat = xp[k].view({-1});
    for (int64_t j = 0; j < flat.numel(); ++j) {
      const double orig = flat[j].item<double>();
      flat[j] = orig + opt.eps;
      const torch::Tensor y_plus = f(xp).reshape({-1}).clone();
      flat[j] = orig - opt.eps;
      const torch::Tensor y_minus = f(xp).reshape({-1}).clone();
      flat[j] = orig;
      const torch::Tensor num = (y_plus - y_minus) / (2.0 * opt.eps);
      const torch::Tensor ana = J_ana[k].select(1, j);
      const torch::Tensor err = (num - ana).abs();
      const torch::Tensor bound = opt.atol + opt.rtol * num.abs();
      stats.max_abs_error = std::max(stats.max_abs_error, err.max().item<double>());
      stats.max_abs_entry = std::max(stats.max_abs_entry, num.abs().max().item<double>());
      stats.entries += n_out;
      if ((err > bound).any().item<bool>() || !torch::isfinite(ana).all().item<bool>()) {
        const int64_t o = (err - bound).argmax().item<int64_t>();
        std::ostringstream msg;
        msg << "Jacobian mismatch: input " << k << " element " << j << ", output " << o << ": autograd "
            << ana[o].item<double>() << " vs numeric " << num[o].item<double>();
        return ::testing::AssertionFailure() << msg.str();
      }
    }
  }
  if (stats_out) *stats_out = stats;
  return ::testing::AssertionSuccess() << "max abs error " << stats.max_abs_error;
}

}  // namespace rdvo::geometry::testing
