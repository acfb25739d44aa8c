// rdvo infer: Stream a video or image folder through the nets: depth PNGs + trajectory.
#include <gflags/gflags.h>

#include <cstdio>
#include <exception>
#include <string>

#include "apps/command.h"
#include "eval/infer.h"

DEFINE_string(input, "", "Image folder (sorted *.png/*.jpg), video file, or HDF5 shard (*.h5; see --drive)");
DECLARE_string(calib);  // shared (apps/shared_flags.cc) scaled K -> out/calib.txt");
DEFINE_int32(reset_every, 0, "Restart both nets' LSTM states every N frames (0 = never; window-size ablation)");
DEFINE_int32(context, 0,
             "Frames of context per output frame: each frame's depth and pose come from fresh LSTM states run "
             "over the last N frames (N network steps per frame). Set it to the training window length "
             "(--seq-len) for unsupervised models (BENCHMARKS.md, lab notebook 9). 0 = carry the states for ever");
DEFINE_bool(npy, false, "Also write float32 depth (metres) as out/npy/<frame>.npy");
DEFINE_bool(preview, true, "Write colour-mapped inverse-depth previews to out/preview/");
DEFINE_int64(max_frames, 0, "Stop after this many frames (0 = all)");
DEFINE_int32(drive, 0, "Drive of a shard --input to stream");
DEFINE_double(fov, 0, "Horizontal field of view in degrees of a camera without --calib (0 = the source's K, "
              "else 81.4, KITTI's, with a warning); stated in infer.json");
DEFINE_int32(every, 0, "Keep every N-th source frame (0 = auto: round(fps / 10) for videos above 15 fps, else all)");
DECLARE_double(camera_height);  // shared (apps/shared_flags.cc)
DECLARE_int32(scale_window);  // shared (apps/shared_flags.cc)
DECLARE_double(ground_min_inlier_ratio);  // shared (apps/shared_flags.cc)
DECLARE_string(checkpoint);  // --checkpoint DIR (defined once in the binary)
DECLARE_string(out);         // --out DIR (defined once in the binary)

namespace {

int Run(int argc, char** argv) {
  try {
    if (argc > 1) throw std::invalid_argument(std::string("unexpected argument '") + argv[1] + "'");
    rdvo::cli::ApplyThreads();
    rdvo::eval::InferOptions o;
    o.checkpoint = FLAGS_checkpoint;
    o.input = FLAGS_input;
    o.out = FLAGS_out;
    o.calib = FLAGS_calib;
    o.reset_every = FLAGS_reset_every;
    o.context = FLAGS_context;
    o.write_npy = FLAGS_npy;
    o.write_preview = FLAGS_preview;
    o.max_frames = FLAGS_max_frames;
    o.shard_drive = FLAGS_drive;
    o.fov_deg = FLAGS_fov;
    o.every = FLAGS_every;
    o.camera_height = FLAGS_camera_height;
    o.scale_window = FLAGS_scale_window;
    o.ground_min_inlier_ratio = FLAGS_ground_min_inlier_ratio;
    o.precision = rdvo::cli::PrecisionFromFlag("rdvo infer");
    const auto s = rdvo::eval::RunInference(o);
    std::printf("%lld frames in %.2f s: %.2f frames/s (network only)\nwrote %s/{depth,preview%s}/, "
                "poses_kitti.txt, poses_tum.txt, infer.json\n",
                static_cast<long long>(s.frames), s.seconds, s.frames_per_second, o.out.c_str(),
                o.write_npy ? ",npy" : "");
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo infer: %s\n", e.what());
    return 1;
  }
}

}  // namespace

RDVO_REGISTER_COMMAND("infer", "Stream a video or image folder through the nets: depth PNGs + trajectory",
                      "rdvo infer --checkpoint CKPT --input DIR|VIDEO|SHARD --out DIR [--calib FILE] "
                      "[--context N | --reset-every N] [--npy] "
                      "[--fov DEG] [--every N] [--camera-height M] [--precision fp32|bf16]",
                      Run);
