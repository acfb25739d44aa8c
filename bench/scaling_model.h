// The scaling model of `rdvo bench scaling` (issue 17), as closed forms a user can plan with. Pure
// arithmetic: no MPI, no torch.
//
//   ring allreduce of B bytes over R ranks, sent as m messages (MPI_Allreduce calls):
//     t_ar(R) = 2(R-1)/R * B / bandwidth + 2(R-1) * alpha * m
//   step(R)       = compute + t_ar(R)        (rdvo: ONE fused allreduce after backward, no overlap)
//   efficiency(R) = compute / step(R)        (throughput of R ranks over R x one rank that never waits)
//
// m: rdvo's allreduce is chunked (train::Communicator::AllreduceSum, at most 4M floats per MPI call),
// every call a ring of 2(R-1) latency-bound steps. alpha and the bandwidth are fitted to measured
// allreduce times (FitLink) or stated (a network's line rate).
//
// DDP-style overlap (bucketed allreduces started while backward still runs) is NOT built in rdvo; the
// model's bound for it: at most the backward part of the compute (backward_fraction x compute) can hide
// allreduce time, and the last bucket never hides:
//   step_overlap(R) = compute + max(t_ar(R) - backward_fraction * compute, t_ar_last_bucket(R)).
#pragma once

#include <cstdint>
#include <vector>

namespace rdvo::bench {

// One link of the ring.
struct LinkModel {
  double alpha_s = 0;    // latency of one ring step (s)
  double bandwidth = 0;  // bytes per second
  // Throws std::invalid_argument naming the field unless alpha >= 0 and bandwidth > 0, both finite.
  void Check() const;
};

// 1 Gbit/s = 1e9 / 8 bytes/s.
double GbitToBytesPerSecond(double gbit_per_s);

// ceil(count / chunk): the MPI_Allreduce calls of rdvo's chunked allreduce of `count` floats.
int64_t AllreduceMessages(int64_t count, int64_t chunk);

// t_ar above; 0 for one rank. Throws std::invalid_argument for ranks < 1, bytes < 0 or messages < 1.
double RingAllreduceSeconds(const LinkModel& link, double bytes, int ranks, int64_t messages);

// A measured allreduce: `bytes` over `ranks` ranks in `messages` calls took `seconds`.
struct AllreduceSample {
  double bytes = 0;
  int ranks = 2;
  int64_t messages = 1;
  double seconds = 0;
};

struct LinkFit {
  LinkModel link;
  double max_relative_error = 0;  // over the samples, |model - measured| / measured
  bool alpha_clamped = false;     // the free fit gave alpha < 0 (below the timer's resolution): alpha = 0
};
// Least squares on the relative error (every sample weighted by 1 / seconds^2, so 1 MB counts as much
// as 300 MB) of t_ar above, linear in (1 / bandwidth, alpha). Throws std::invalid_argument when fewer
// than two samples are given, a sample is not positive, or the samples cannot separate latency from
// bandwidth (all with the same bytes-per-message ratio); std::runtime_error when the fitted bandwidth is
// not positive.
LinkFit FitLink(const std::vector<AllreduceSample>& samples);

// The two regimes of a measured sweep, each fitted where it dominates: the latency from the small sizes
// (bytes <= latency_max_bytes: FitLink's alpha), the bandwidth from the large ones (bytes >=
// bandwidth_min_bytes, beyond the caches, the regime of a gradient buffer) with that latency subtracted,
// by the same relative least squares. max_relative_error is over the large sizes (what the model predicts:
// in-cache sizes run faster than the one link says). Throws as FitLink, and std::invalid_argument when a
// regime has no sample.
LinkFit FitLinkTwoRegimes(const std::vector<AllreduceSample>& samples, double latency_max_bytes,
                          double bandwidth_min_bytes);

struct StepPrediction {
  int ranks = 1;
  double compute_s = 0, allreduce_s = 0, step_s = 0, efficiency = 1;
  double overlap_step_s = 0, overlap_efficiency = 1;  // the bound for overlap (not built)
};
// The model above for one rank count. bytes: the fused buffer; messages: its MPI calls; last_bucket_bytes:
// the smallest allreduce that overlap could not hide (e.g. one chunk). Throws std::invalid_argument for
// compute <= 0 or backward_fraction outside [0, 1].
StepPrediction PredictStep(double compute_s, const LinkModel& link, double bytes, int64_t messages, int ranks,
                           double backward_fraction, double last_bucket_bytes);

// Optimiser steps of one epoch on `ranks` ranks with `batch` windows per rank, as rdvo's
// pipeline::DistributedSampler counts them: ceil(ceil(windows / ranks) / batch).
int64_t StepsPerEpoch(int64_t windows, int ranks, int batch);

// Ranks 2, 4, 8, ... up to max_ranks (and max_ranks itself when it is not a power of two).
std::vector<int> PowersOfTwoRanks(int max_ranks);

}  // namespace rdvo::bench
