// rdvo synth: Render a synthetic textured scene with exact depth and poses (KITTI odometry layout).
#include <gflags/gflags.h>

#include <chrono>
#include <cstdio>
#include <exception>

#include "apps/command.h"
#include "preprocess/synth.h"

// Shared with other subcommands (apps/shared_flags.cc): --out, --frames (0 = 100), --height/--width
// (0 = 128x416), --seed, --max-depth (0 = 200 m).
DECLARE_string(out);
DECLARE_int32(frames);
DECLARE_int32(height);
DECLARE_int32(width);
DECLARE_uint64(seed);
DECLARE_double(max_depth);
DEFINE_int32(num_sequences, 1, "Number of sequences (00, 01, ...), each with its own seed");
DEFINE_bool(stops, false, "Stand still once per --stop_every frames (exercises the keyframe rule)");
DEFINE_int32(stop_every, 100, "With --stops: one stop centred in every block of this many frames");
DEFINE_bool(turns, false, "Smooth left/right turns of 40-90 degrees along the path");
DEFINE_double(speed, 10.0, "Driving speed in m/s (10 m/s at 10 Hz = 1 m per frame)");
DEFINE_double(speed_spread, 0.0,
              "Per-sequence cruise speed = --speed * U(1 - s, 1 + s), seeded (0 = all sequences at --speed)");
DEFINE_double(speed_jitter, 0.0, "Smooth speed variation within a sequence, +- this fraction of the cruise speed");
DEFINE_double(fps, 10.0, "Frame rate (Hz)");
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
  // Shared flags: unset means synth's own default; an explicit value (even 0) is checked by Check().
  const auto given = [](const char* name) { return !gflags::GetCommandLineFlagInfoOrDie(name).is_default; };
  options.frames = given("frames") ? FLAGS_frames : 100;
  options.height = given("height") ? FLAGS_height : 128;
  options.width = given("width") ? FLAGS_width : 416;
  options.seed = FLAGS_seed;
  options.sequences = FLAGS_num_sequences;
  options.stops = FLAGS_stops;
  options.stop_every_frames = FLAGS_stop_every;
  options.turns = FLAGS_turns;
  options.speed = FLAGS_speed;
  options.speed_spread = FLAGS_speed_spread;
  options.speed_jitter = FLAGS_speed_jitter;
  options.fps = FLAGS_fps;
  options.max_depth = given("max_depth") ? FLAGS_max_depth : 200.0;
  options.png_compression = FLAGS_png_compression;
  options.jobs = std::max(1, rdvo::cli::RequestedThreads());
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
                      "rdvo synth --out DIR [--frames N] [--height 128 --width 416] [--seed S] [--num-sequences K] "
                      "[--stops] [--turns] [--speed m/s] [--speed-spread 0.5] [--speed-jitter 0.3]",
                      Run);
