// rdvo synth: Render a synthetic textured scene with exact depth and poses (KITTI odometry layout).
#include <gflags/gflags.h>

#include <chrono>
#include <cstdio>
#include <exception>

#include "apps/command.h"
#include "preprocess/synth.h"

DEFINE_string(out, "", "Output folder (KITTI odometry layout: sequences/NN/{image_2,depth}, poses/NN.txt)");
DEFINE_int32(frames, 100, "Frames per sequence");
DEFINE_int32(height, 128, "Image height (pixels)");
DEFINE_int32(width, 416, "Image width (pixels)");
DEFINE_uint64(seed, 0, "Scene seed; sequence k uses seed + k");
DEFINE_int32(sequences, 1, "Number of sequences (00, 01, ...), each with its own seed");
DEFINE_bool(stops, false, "Stand still once per --stop_every frames (exercises the keyframe rule)");
DEFINE_int32(stop_every, 100, "With --stops: one stop centred in every block of this many frames");
DEFINE_bool(turns, false, "Smooth left/right turns of 40-90 degrees along the path");
DEFINE_double(speed, 10.0, "Driving speed in m/s (10 m/s at 10 Hz = 1 m per frame)");
DEFINE_double(fps, 10.0, "Frame rate (Hz)");
DEFINE_double(max_depth, 200.0, "Hits farther than this (m) are sky: depth 0");
DEFINE_int32(png_compression, 1, "PNG compression level 0..9");

namespace {
int Run(int argc, char** argv) {
  if (argc > 1) {
    std::fprintf(stderr, "rdvo synth: unexpected argument '%s' (see rdvo synth --help)\n", argv[1]);
    return 1;
  }
  if (FLAGS_out.empty()) {
    std::fprintf(stderr, "rdvo synth: --out DIR is required\n");
    return 1;
  }
  rdvo::cli::ApplyThreads();
  rdvo::preprocess::SynthOptions options;
  options.frames = FLAGS_frames;
  options.height = FLAGS_height;
  options.width = FLAGS_width;
  options.seed = FLAGS_seed;
  options.sequences = FLAGS_sequences;
  options.stops = FLAGS_stops;
  options.stop_every_frames = FLAGS_stop_every;
  options.turns = FLAGS_turns;
  options.speed = FLAGS_speed;
  options.fps = FLAGS_fps;
  options.max_depth = FLAGS_max_depth;
  options.png_compression = FLAGS_png_compression;
  try {
    const auto t0 = std::chrono::steady_clock::now();
    rdvo::preprocess::SynthesiseScene(options, FLAGS_out);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::fprintf(stderr, "rdvo synth: wrote %d sequence(s) x %d frames (%dx%d) to %s in %.2f s\n",
                 options.sequences, options.frames, options.width, options.height, FLAGS_out.c_str(), s);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo synth: %s\n", e.what());
    return 1;
  }
  return 0;
}
}  // namespace

RDVO_REGISTER_COMMAND("synth", "Render a synthetic textured scene with exact depth and poses (KITTI odometry layout)",
                      "rdvo synth --out DIR [--frames N] [--height 128 --width 416] [--seed S] [--sequences K] "
                      "[--stops] [--turns] [--speed m/s]",
                      Run);
