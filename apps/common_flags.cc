// Flags shared by several subcommands.
#include <gflags/gflags.h>
#include <glog/logging.h>
#include <omp.h>
#include <torch/torch.h>

#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <thread>

#include "apps/command.h"

DECLARE_string(precision);  // apps/shared_flags.cc

DEFINE_int32(threads, 0,
             "Threads per process for LibTorch/OpenMP (0 = cores / MPI ranks on this node, at least 1)");

namespace rdvo::cli {

int RequestedThreads() {
  if (FLAGS_threads < 0)
    throw std::invalid_argument("--threads must be >= 0 (0 = automatic; got " + std::to_string(FLAGS_threads) + ")");
  if (FLAGS_threads > 0) return FLAGS_threads;
  int ranks_here = 1;
  for (const char* var : {"OMPI_COMM_WORLD_LOCAL_SIZE", "SLURM_NTASKS_PER_NODE", "MPI_LOCALNRANKS"}) {
    if (const char* v = std::getenv(var)) {
      ranks_here = std::max(1, std::atoi(v));
      break;
    }
  }
  const int cores = std::max(1u, std::thread::hardware_concurrency());
  return std::max(1, cores / ranks_here);
}

int ApplyThreads() {
  const int n = RequestedThreads();
  torch::set_num_threads(n);
  omp_set_num_threads(n);
  return n;
}

model::Precision PrecisionFromFlag(const std::string& command, bool report) {
  const model::Precision p = model::ParsePrecision(FLAGS_precision);
  const std::string warning = model::CheckPrecision(p, model::DetectBf16Isa());
  if (report && !warning.empty()) std::fprintf(stderr, "%s: %s\n", command.c_str(), warning.c_str());
  return p;
}

}  // namespace rdvo::cli
