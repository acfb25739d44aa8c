// bench/scaling_model.h against hand-computed numbers, the fit on synthetic points, and the counting
// helpers of bench/scaling.h (split windows, Trainer step times).
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <stdexcept>
#include <vector>

#include "bench/scaling.h"
#include "bench/scaling_model.h"
#include "tests/test_util.h"

namespace rdvo::bench {
namespace {

TEST(ScalingModel, RingAllreduceByHand) {
  const LinkModel link{10e-6, 1e9};  // 10 us per ring step, 1 GB/s
  // R = 4, 100 MB in 3 calls: 2*3/4 * 1e8 / 1e9 = 0.15 s, + 2*3 * 10 us * 3 = 180 us.
  EXPECT_NEAR(RingAllreduceSeconds(link, 1e8, 4, 3), 0.15018, 1e-12);
  // R = 2, one call: 1e8 / 1e9 + 2 * 10 us.
  EXPECT_NEAR(RingAllreduceSeconds(link, 1e8, 2, 1), 0.10002, 1e-12);
  // R = 256: 2*255/256 * 0.1 s + 510 * 10 us.
  EXPECT_NEAR(RingAllreduceSeconds(link, 1e8, 256, 1), 0.19921875 + 0.0051, 1e-12);
  EXPECT_EQ(RingAllreduceSeconds(link, 1e8, 1, 1), 0.0);
  EXPECT_THROW(RingAllreduceSeconds(link, 1e8, 0, 1), std::invalid_argument);
  EXPECT_THROW(RingAllreduceSeconds(LinkModel{0, 0}, 1e8, 2, 1), std::invalid_argument);
  EXPECT_THROW(RingAllreduceSeconds(LinkModel{-1e-6, 1e9}, 1e8, 2, 1), std::invalid_argument);
}

TEST(ScalingModel, UnitsAndMessages) {
  EXPECT_DOUBLE_EQ(GbitToBytesPerSecond(10), 1.25e9);
  EXPECT_DOUBLE_EQ(GbitToBytesPerSecond(100), 12.5e9);
  EXPECT_EQ(AllreduceMessages(20000000, int64_t{1} << 22), 5);  // 20 M floats in chunks of 4,194,304
  EXPECT_EQ(AllreduceMessages(int64_t{1} << 22, int64_t{1} << 22), 1);
  EXPECT_EQ(AllreduceMessages((int64_t{1} << 22) + 1, int64_t{1} << 22), 2);
  EXPECT_EQ(AllreduceMessages(0, 8), 1);
  EXPECT_THROW(AllreduceMessages(5, 0), std::invalid_argument);
}

TEST(ScalingModel, StepEfficiencyAndOverlapBoundByHand) {
  const LinkModel link{0.0, 1e9};
  // compute 1 s; 1 GB over 2 ranks: t_ar = 1 s, step 2 s, efficiency 50 %.
  const StepPrediction p = PredictStep(1.0, link, 1e9, 1, 2, 0.5, 1e8);
  EXPECT_DOUBLE_EQ(p.allreduce_s, 1.0);
  EXPECT_DOUBLE_EQ(p.step_s, 2.0);
  EXPECT_DOUBLE_EQ(p.efficiency, 0.5);
  // Overlap (not built): half the compute hides 0.5 s of the 1 s allreduce -> 1.5 s.
  EXPECT_DOUBLE_EQ(p.overlap_step_s, 1.5);
  EXPECT_NEAR(p.overlap_efficiency, 1.0 / 1.5, 1e-15);
  // All of the compute could hide it, but never the last 100 MB bucket (0.1 s).
  EXPECT_DOUBLE_EQ(PredictStep(1.0, link, 1e9, 1, 2, 1.0, 1e8).overlap_step_s, 1.1);
  // R = 8 at 10 Gbit/s, alpha 20 us, 300 MB in 18 calls, compute 4 s:
  // 2*7/8 * 3e8 / 1.25e9 = 0.42 s, + 14 * 20 us * 18 = 5.04 ms.
  const StepPrediction q = PredictStep(4.0, LinkModel{20e-6, GbitToBytesPerSecond(10)}, 3e8, 18, 8, 0.0, 1.6e7);
  EXPECT_NEAR(q.allreduce_s, 0.42504, 1e-12);
  EXPECT_NEAR(q.efficiency, 4.0 / 4.42504, 1e-12);
  EXPECT_DOUBLE_EQ(q.overlap_step_s, q.step_s);  // nothing to hide behind
  EXPECT_THROW(PredictStep(0.0, link, 1e9, 1, 2, 0.5, 1e8), std::invalid_argument);
  EXPECT_THROW(PredictStep(1.0, link, 1e9, 1, 2, 1.5, 1e8), std::invalid_argument);
}

// Points made by the model itself (chunked as rdvo chunks): the fit gives back alpha and bandwidth.
TEST(ScalingModel, FitRecoversLatencyAndBandwidth) {
  const LinkModel truth{25e-6, 3e9};
  std::vector<AllreduceSample> samples;
  for (double mb : {0.004, 0.064, 1.0, 4.0, 16.0, 64.0, 316.0}) {
    const double bytes = mb * 1e6;
    const int64_t messages = AllreduceMessages(static_cast<int64_t>(bytes / 4), int64_t{1} << 22);
    samples.push_back({bytes, 2, messages, RingAllreduceSeconds(truth, bytes, 2, messages)});
  }
  const LinkFit exact = FitLink(samples);
  EXPECT_NEAR(exact.link.alpha_s, truth.alpha_s, 1e-9 * truth.alpha_s);
  EXPECT_NEAR(exact.link.bandwidth, truth.bandwidth, 1e-9 * truth.bandwidth);
  EXPECT_LT(exact.max_relative_error, 1e-9);
  EXPECT_FALSE(exact.alpha_clamped);
  // +-3 % noise, alternating: both within a few per cent, and the error is reported.
  for (size_t i = 0; i < samples.size(); ++i) samples[i].seconds *= i % 2 ? 1.03 : 0.97;
  const LinkFit noisy = FitLink(samples);
  EXPECT_NEAR(noisy.link.alpha_s, truth.alpha_s, 0.06 * truth.alpha_s);
  EXPECT_NEAR(noisy.link.bandwidth, truth.bandwidth, 0.06 * truth.bandwidth);
  EXPECT_GT(noisy.max_relative_error, 0.02);
  EXPECT_LT(noisy.max_relative_error, 0.07);
  // Samples of 4 ranks fit the same link.
  std::vector<AllreduceSample> four;
  for (double bytes : {1e6, 1e8})
    four.push_back({bytes, 4, 1, RingAllreduceSeconds(truth, bytes, 4, 1)});
  EXPECT_NEAR(FitLink(four).link.bandwidth, truth.bandwidth, 1e-9 * truth.bandwidth);
}

// A sweep whose small sizes run from cache (10 GB/s) and whose large ones from memory (2 GB/s): the
// two-regime fit takes the latency from the first and the bandwidth from the second, exactly.
TEST(ScalingModel, TwoRegimeFitTakesLatencyFromSmallAndBandwidthFromLargeSizes) {
  const LinkModel cache{5e-6, 10e9}, memory{5e-6, 2e9};
  std::vector<AllreduceSample> samples;
  for (double mb : {0.004, 0.064, 1.0})
    samples.push_back({mb * 1e6, 2, 1, RingAllreduceSeconds(cache, mb * 1e6, 2, 1)});
  for (double mb : {4.0})  // between the regimes: used by neither
    samples.push_back({mb * 1e6, 2, 1, 1.0});
  for (double mb : {16.0, 64.0, 316.0}) {
    const int64_t messages = AllreduceMessages(static_cast<int64_t>(mb * 1e6 / 4), int64_t{1} << 22);
    samples.push_back({mb * 1e6, 2, messages, RingAllreduceSeconds(memory, mb * 1e6, 2, messages)});
  }
  const LinkFit f = FitLinkTwoRegimes(samples, 1e6, 16e6);
  EXPECT_NEAR(f.link.alpha_s, 5e-6, 1e-15);
  EXPECT_NEAR(f.link.bandwidth, 2e9, 1e-6 * 2e9);
  EXPECT_LT(f.max_relative_error, 1e-9);
  // One fit over everything is pulled to neither regime's bandwidth.
  const LinkFit one = FitLink(samples);
  EXPECT_GT(std::abs(one.link.bandwidth - 2e9), 0.1 * 2e9);
  EXPECT_THROW(FitLinkTwoRegimes(samples, 1e6, 400e6), std::invalid_argument);   // no large sample
  EXPECT_THROW(FitLinkTwoRegimes(samples, 0.01e6, 16e6), std::invalid_argument);  // one small sample
}

TEST(ScalingModel, FitRefusesWhatItCannotSeparate) {
  EXPECT_THROW(FitLink({{1e6, 2, 1, 1e-3}}), std::invalid_argument);
  // Same bytes per message: latency and bandwidth are not separable.
  EXPECT_THROW(FitLink({{1e6, 2, 1, 1e-3}, {2e6, 2, 2, 2e-3}}), std::invalid_argument);
  EXPECT_THROW(FitLink({{1e6, 2, 1, 0.0}, {2e6, 2, 1, 2e-3}}), std::invalid_argument);
  // Times that do not grow with the size.
  EXPECT_THROW(FitLink({{1e6, 2, 1, 2e-3}, {1e8, 2, 1, 1e-3}}), std::runtime_error);
  // A negative intercept (latency below resolution) is clamped to 0 and said so.
  const LinkFit f = FitLink({{1e6, 2, 1, 0.9e-3}, {1e8, 2, 1, 99.9e-3}});
  EXPECT_TRUE(f.alpha_clamped);
  EXPECT_EQ(f.link.alpha_s, 0.0);
  EXPECT_NEAR(f.link.bandwidth, 1.06e9, 0.01e9);  // weighted refit of the bandwidth alone
}

TEST(ScalingModel, StepsPerEpochAsTheDistributedSamplerCounts) {
  EXPECT_EQ(StepsPerEpoch(10, 4, 1), 3);  // ceil(10 / 4) windows per rank
  EXPECT_EQ(StepsPerEpoch(10, 4, 2), 2);
  EXPECT_EQ(StepsPerEpoch(10, 1, 1), 10);
  EXPECT_EQ(StepsPerEpoch(37000, 128, 1), 290);
  EXPECT_THROW(StepsPerEpoch(0, 1, 1), std::invalid_argument);
  EXPECT_EQ(PowersOfTwoRanks(256), (std::vector<int>{2, 4, 8, 16, 32, 64, 128, 256}));
  EXPECT_EQ(PowersOfTwoRanks(100), (std::vector<int>{2, 4, 8, 16, 32, 64, 100}));
}

TEST(ScalingBench, CountsTheWindowsOfASplitList) {
  rdvo::testing::TempDir dir("rdvo-scaling");
  const auto path = dir / "split.txt";
  {
    std::ofstream f(path);
    for (int i = 1; i <= 12; ++i) f << "2011_09_26/2011_09_26_drive_0001_sync " << i << " l\n";
    for (int i = 1; i <= 5; ++i) f << "2011_09_26/2011_09_26_drive_0001_sync " << i << " r\n";  // too short
    for (int i = 30; i >= 21; --i) f << "2011_09_28/2011_09_28_drive_0002_sync " << i << " l\n";
    f << "2011_09_28/2011_09_28_drive_0002_sync 25 l\n";  // listed twice: one frame
  }
  const SplitWindows w = CountSplitWindows(path.string(), 10, 1);
  EXPECT_EQ(w.frames, 27);
  EXPECT_EQ(w.sequences, 3);
  EXPECT_EQ(w.windows, 3 + 0 + 1);  // 12 - 10 + 1, none, 10 - 10 + 1
  EXPECT_EQ(CountSplitWindows(path.string(), 10, 2).windows, 2 + 0 + 1);
  std::ofstream(dir / "bad.txt") << "2011_09_26/2011_09_26_drive_0001_sync 3 l\n2011_09_26 x\n";
  try {
    CountSplitWindows((dir / "bad.txt").string(), 10, 1);
    FAIL() << "no error for a malformed line";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("bad.txt:2"), std::string::npos) << e.what();
  }
}

// The shipped split: 39,810 frames of 64 (drive, camera) sequences -> 39,245 windows of 10 (sum of
// max(0, n - 9) over the sequences, counted independently with a few lines of Python).
TEST(ScalingBench, EigenZhouTrainSplit) {
  RDVO_REQUIRE_SHARED_DATA(data);
  const auto path = data / "splits" / "eigen_zhou_train_files.txt";
  std::ifstream in(path);
  int64_t lines = 0;
  for (std::string l; std::getline(in, l);) lines += !l.empty();
  const SplitWindows w = CountSplitWindows(path.string(), 10, 1);
  EXPECT_EQ(lines, 39810);
  EXPECT_EQ(w.frames, lines);  // every line names a different frame
  EXPECT_EQ(w.sequences, 64);
  EXPECT_EQ(w.windows, 39245);
}

TEST(ScalingBench, ReadsTheTrainersStepTimesAfterTheWarmup) {
  rdvo::testing::TempDir dir("rdvo-scaling");
  {
    std::ofstream f(dir / "metrics.jsonl");
    f << R"({"event":"start"})" << "\n";
    f << R"({"step":1,"step_time":9.0,"allreduce_time":5.0})" << "\n";
    f << R"({"step":2,"step_time":2.0,"allreduce_time":0.2})" << "\n";
    f << R"({"step":3,"step_time":4.0,"allreduce_time":0.4})" << "\n";
    f << R"({"step":4,"step_time":3.0,"allreduce_time":0.1})" << "\n";
  }
  const TrainerStepTimes t = ReadTrainerStepTimes((dir / "metrics.jsonl").string(), 1);
  EXPECT_EQ(t.steps, 3);
  EXPECT_DOUBLE_EQ(t.step_median_s, 3.0);
  EXPECT_DOUBLE_EQ(t.step_mean_s, 3.0);
  EXPECT_DOUBLE_EQ(t.allreduce_median_s, 0.2);
  EXPECT_THROW(ReadTrainerStepTimes((dir / "metrics.jsonl").string(), 4), std::runtime_error);
}

}  // namespace
}  // namespace rdvo::bench
