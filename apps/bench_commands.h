// Benchmarks of `rdvo bench` that live outside apps/cmd_bench.cc (which holds the dispatch table):
// train step vs Python, streaming inference, SGEMM peak vs convolution GFLOP/s, 1x2 vs 2x1 ranks, the
// scaling model.
// All of them print tables meant for BENCHMARKS.md; none of them is a test.
#pragma once

#include <string>
#include <vector>

#include "apps/command.h"
#include "bench/train_step.h"

namespace rdvo::cli::bench {

int BenchTrain(int argc, char** argv);
int BenchInfer(int argc, char** argv);
int BenchGemm(int argc, char** argv);
// 1 rank x 2 threads vs 2 ranks x 1 thread (and 1 x 1) of the real Trainer under mpirun.
int BenchRanks(int argc, char** argv);
// The scaling model (bench/scaling.h): allreduce vs size over shm and TCP, Trainer steps, predictions.
int BenchScaling(int argc, char** argv);
// The per-rank worker of `bench scaling`'s allreduce sweeps (bench/scaling.h RunAllreduceWorker).
int BenchAllreduceRank(int argc, char** argv);
// Training from scratch on synthetic sequences, held-out depth/odometry metrics vs steps (bench/learn.h).
int BenchLearn(int argc, char** argv);
// The per-rank worker `rdvo bench ranks` and `bench scaling` launch (runs the real Trainer).
int BenchTrainRank(int argc, char** argv);

// Peak resident set size since the last ResetPeakRss() (bench/train_step.h).
using rdvo::bench::PeakRssMb;
using rdvo::bench::ResetPeakRss;
// The non-empty items of `s` split at `sep` ("tiny,,small" -> {tiny, small}).
using cli::SplitList;
// Runs `cmd` through the shell, returns its stdout+stderr; throws with the output on a non-zero exit.
std::string RunCapture(const std::string& cmd);

}  // namespace rdvo::cli::bench
