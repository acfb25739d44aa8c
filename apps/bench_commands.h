// Benchmarks of `rdvo bench` that live outside apps/cmd_bench.cc (which holds the dispatch table):
// train step vs Python, streaming inference, SGEMM peak vs convolution GFLOP/s, data-parallel scaling.
// All of them print tables meant for BENCHMARKS.md; none of them is a test.
#pragma once

#include <string>
#include <vector>

#include "apps/command.h"

namespace rdvo::cli::bench {

int BenchTrain(int argc, char** argv);
int BenchInfer(int argc, char** argv);
int BenchGemm(int argc, char** argv);
int BenchScaling(int argc, char** argv);
// Training from scratch on synthetic sequences, held-out depth/odometry metrics vs steps (bench/learn.h).
int BenchLearn(int argc, char** argv);
// The per-rank worker `rdvo bench scaling` launches under mpirun (runs the real Trainer).
int BenchTrainRank(int argc, char** argv);

// Peak resident set size since the last ResetPeakRss() (VmHWM; falls back to ru_maxrss).
void ResetPeakRss();
double PeakRssMb();
// The non-empty items of `s` split at `sep` ("tiny,,small" -> {tiny, small}).
using cli::SplitList;
// Runs `cmd` through the shell, returns its stdout+stderr; throws with the output on a non-zero exit.
std::string RunCapture(const std::string& cmd);

}  // namespace rdvo::cli::bench
