#include "bench/scaling_model.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace rdvo::bench {

void LinkModel::Check() const {
  if (!(std::isfinite(alpha_s) && alpha_s >= 0))
    throw std::invalid_argument("link latency alpha must be >= 0 s, got " + std::to_string(alpha_s));
  if (!(std::isfinite(bandwidth) && bandwidth > 0))
    throw std::invalid_argument("link bandwidth must be > 0 bytes/s, got " + std::to_string(bandwidth));
}

double GbitToBytesPerSecond(double gbit_per_s) { return gbit_per_s * 1e9 / 8.0; }

int64_t AllreduceMessages(int64_t count, int64_t chunk) {
  if (count < 0 || chunk < 1)
    throw std::invalid_argument("allreduce of " + std::to_string(count) + " values in chunks of " +
                                std::to_string(chunk) + ": need count >= 0 and chunk >= 1");
  return std::max<int64_t>(1, (count + chunk - 1) / chunk);
}

double RingAllreduceSeconds(const LinkModel& link, double bytes, int ranks, int64_t messages) {
  link.Check();
  if (ranks < 1 || !(bytes >= 0) || messages < 1)
    throw std::invalid_argument("ring allreduce needs ranks >= 1, bytes >= 0 and messages >= 1 (got " +
                                std::to_string(ranks) + ", " + std::to_string(bytes) + ", " +
                                std::to_string(messages) + ")");
  const double r = ranks;
  return 2.0 * (r - 1.0) / r * bytes / link.bandwidth + 2.0 * (r - 1.0) * link.alpha_s * static_cast<double>(messages);
}

LinkFit FitLink(const std::vector<AllreduceSample>& samples) {
  if (samples.size() < 2)
    throw std::invalid_argument("fitting latency and bandwidth needs at least 2 allreduce samples, got " +
                                std::to_string(samples.size()));
  // t = x1 * u + x2 * alpha with u = 1 / bandwidth; weights 1 / t^2 (relative error).
  double s11 = 0, s12 = 0, s22 = 0, b1 = 0, b2 = 0;
  for (const auto& s : samples) {
    if (!(s.bytes > 0 && s.seconds > 0 && s.ranks >= 2 && s.messages >= 1))
      throw std::invalid_argument("allreduce sample of " + std::to_string(s.bytes) + " bytes, " +
                                  std::to_string(s.seconds) + " s, " + std::to_string(s.ranks) +
                                  " ranks: needs bytes > 0, seconds > 0, ranks >= 2, messages >= 1");
    const double r = s.ranks, w = 1.0 / (s.seconds * s.seconds);
    const double x1 = 2.0 * (r - 1.0) / r * s.bytes, x2 = 2.0 * (r - 1.0) * static_cast<double>(s.messages);
    s11 += w * x1 * x1;
    s12 += w * x1 * x2;
    s22 += w * x2 * x2;
    b1 += w * x1 * s.seconds;
    b2 += w * x2 * s.seconds;
  }
  const double det = s11 * s22 - s12 * s12;
  if (!(det > 1e-12 * s11 * s22))
    throw std::invalid_argument("the allreduce samples cannot separate latency from bandwidth: every sample has "
                                "the same bytes per message (measure at least two sizes)");
  LinkFit fit;
  double u = (b1 * s22 - b2 * s12) / det;
  double alpha = (s11 * b2 - s12 * b1) / det;
  if (alpha < 0) {
    alpha = 0;
    u = b1 / s11;
    fit.alpha_clamped = true;
  }
  if (!(u > 0))
    throw std::runtime_error("the fitted bandwidth is not positive: the allreduce times do not grow with the size");
  fit.link.alpha_s = alpha;
  fit.link.bandwidth = 1.0 / u;
  for (const auto& s : samples)
    fit.max_relative_error = std::max(
        fit.max_relative_error,
        std::abs(RingAllreduceSeconds(fit.link, s.bytes, s.ranks, s.messages) - s.seconds) / s.seconds);
  return fit;
}

LinkFit FitLinkTwoRegimes(const std::vector<AllreduceSample>& samples, double latency_max_bytes,
                          double bandwidth_min_bytes) {
  std::vector<AllreduceSample> small, large;
  for (const auto& s : samples) {
    if (s.bytes <= latency_max_bytes) small.push_back(s);
    if (s.bytes >= bandwidth_min_bytes) large.push_back(s);
  }
  if (large.empty())
    throw std::invalid_argument("no allreduce sample of >= " + std::to_string(bandwidth_min_bytes) +
                                " bytes to fit the bandwidth to");
  LinkFit fit;
  const LinkFit latency = FitLink(small);  // throws for fewer than 2 small samples
  fit.link.alpha_s = latency.link.alpha_s;
  fit.alpha_clamped = latency.alpha_clamped;
  // t - x2 * alpha = x1 * u, weights 1 / t^2.
  double s11 = 0, b1 = 0;
  for (const auto& s : large) {
    const double r = s.ranks, w = 1.0 / (s.seconds * s.seconds);
    const double x1 = 2.0 * (r - 1.0) / r * s.bytes, x2 = 2.0 * (r - 1.0) * static_cast<double>(s.messages);
    s11 += w * x1 * x1;
    b1 += w * x1 * (s.seconds - x2 * fit.link.alpha_s);
  }
  if (!(b1 > 0)) throw std::runtime_error("the fitted bandwidth is not positive: the latency explains the large sizes");
  fit.link.bandwidth = s11 / b1;
  for (const auto& s : large)
    fit.max_relative_error =
        std::max(fit.max_relative_error,
                 std::abs(RingAllreduceSeconds(fit.link, s.bytes, s.ranks, s.messages) - s.seconds) / s.seconds);
  return fit;
}

StepPrediction PredictStep(double compute_s, const LinkModel& link, double bytes, int64_t messages, int ranks,
                           double backward_fraction, double last_bucket_bytes) {
  if (!(compute_s > 0)) throw std::invalid_argument("compute time must be > 0 s, got " + std::to_string(compute_s));
  if (!(backward_fraction >= 0 && backward_fraction <= 1))
    throw std::invalid_argument("backward fraction must be in [0, 1], got " + std::to_string(backward_fraction));
  StepPrediction p;
  p.ranks = ranks;
  p.compute_s = compute_s;
  p.allreduce_s = RingAllreduceSeconds(link, bytes, ranks, messages);
  p.step_s = compute_s + p.allreduce_s;
  p.efficiency = compute_s / p.step_s;
  const double last = std::min(p.allreduce_s, RingAllreduceSeconds(link, std::min(bytes, last_bucket_bytes), ranks, 1));
  p.overlap_step_s = compute_s + std::max(p.allreduce_s - backward_fraction * compute_s, last);
  p.overlap_efficiency = compute_s / p.overlap_step_s;
  return p;
}

int64_t StepsPerEpoch(int64_t windows, int ranks, int batch) {
  if (windows < 1 || ranks < 1 || batch < 1)
    throw std::invalid_argument("steps per epoch need windows, ranks and batch >= 1 (got " + std::to_string(windows) +
                                ", " + std::to_string(ranks) + ", " + std::to_string(batch) + ")");
  const int64_t per_rank = (windows + ranks - 1) / ranks;
  return (per_rank + batch - 1) / batch;
}

std::vector<int> PowersOfTwoRanks(int max_ranks) {
  std::vector<int> out;
  for (int r = 2; r <= max_ranks; r *= 2) out.push_back(r);
  if (max_ranks >= 2 && out.back() != max_ranks) out.push_back(max_ranks);
  return out;
}

}  // namespace rdvo::bench
