// rdvo preprocess: Read KITTI raw/odometry/image folders, select 0.3 m keyframes, write HDF5 shards.
#include <gflags/gflags.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <sstream>
#include <string>
#include <vector>

#include "apps/command.h"
#include "preprocess/preprocess.h"

DEFINE_string(drives, "", "KITTI raw: comma-separated drives (folder names, <date>/<folder> or 4-digit numbers); empty = all");
DEFINE_string(camera, "02", "Camera: KITTI raw 02|03|both; KITTI odometry 2|3|both (also 0|1)");
DEFINE_string(depth_source, "auto", "KITTI raw depth GT: auto (velodyne .bin, else PackNet .npz, else none)|velodyne|npz|none");
DEFINE_string(sequences, "", "KITTI odometry: comma-separated sequences (e.g. 00,01); empty = all");
DEFINE_string(images, "", "Plain folder of images named by frame number (grayscale is replicated to RGB)");
DECLARE_string(calib);  // shared (apps/shared_flags.cc)
DEFINE_int32(calib_row, 0, "Plain folder: which camera line of --calib the images come from (poses are of line 0's camera)");
DEFINE_string(poses, "", "Plain folder: pose file (KITTI 12/13 numbers or TUM), camera-to-world");
DEFINE_string(pose_format, "auto", "Plain folder: auto|kitti|kitti13|tum");
DEFINE_string(depth, "", "Plain folder: optional folder of uint16 depth PNGs (metres*256), same frame numbers");
DEFINE_string(name, "", "Plain folder: drive name stored in the shard (default <parent>/<images folder>)");
DEFINE_double(min_baseline, 0.3, "Keyframe rule: keep a frame >= this many metres from the last kept one (needs poses)");
DEFINE_double(min_flow_px, -1, "Without poses: keep a frame when the median LK flow from the last kept one is >= P px "
              "(at output resolution; 0 keeps all; -1 = off)");
DEFINE_int32(seq_len, 10, "Frames per window");
DEFINE_int32(stride, 1, "Window start stride (in keyframes; with --window-sampling per-frame in raw frames)");
DEFINE_string(window_sampling, "keyframes",
              "keyframes: thin each drive once (--min-baseline), windows of --seq-len consecutive keyframes | "
              "per-frame (the released code): a window starts at every raw frame, grown greedily by frames "
              ">= --min-baseline from its last accepted one; incomplete windows at a drive's end are dropped "
              "(needs poses)");
DEFINE_int32(compression, 2, "Deflate level 0..9 for frames/depth: 1..3 ISA-L (fast), 4..9 zlib (denser), 0 = off");
DEFINE_bool(hdf5_shuffle, true, "HDF5 shuffle filter before deflate");
DEFINE_double(shard_size_mb, 1024, "Shard size cap (uncompressed frame bytes; whole drives per shard)");
DEFINE_int32(jobs, 1, "Drives processed in parallel; --threads (0 = cores) is shared among them, each job decoding, resizing and compressing its frames on its share");
DEFINE_int32(task_index, 0, "This task's index in a split job (Slurm array / MPI rank)");
DEFINE_int32(task_count, 1, "Number of tasks of a split job (each writes manifest.task-I-of-N.json)");
DEFINE_bool(merge_manifests, false, "Join --out's manifest.task-*-of-N.json into manifest.json and exit");
DEFINE_bool(progress, true, "Progress line on stderr");
// Shared with other subcommands (defined once elsewhere in the binary): --out DIR (output folder),
// --kitti_raw ROOT, --kitti_odom ROOT, --height/--width (output size; 0 = 128 x 416).
DECLARE_string(out);
DECLARE_string(kitti_raw);
DECLARE_string(kitti_odom);
DECLARE_int32(height);
DECLARE_int32(width);

namespace {

using rdvo::cli::SplitList;

std::vector<int> ParseCameras(const std::string& s, bool raw) {
  if (s == "both") return raw ? std::vector<int>{2, 3} : std::vector<int>{2, 3};
  std::vector<int> out;
  for (const auto& c : SplitList(s)) {
    try {
      size_t used = 0;
      const int v = std::stoi(c, &used);
      if (used != c.size()) throw std::invalid_argument(c);
      out.push_back(v);
    } catch (const std::exception&) {
      throw std::invalid_argument("--camera: '" + c + "' is not a camera number (02, 03, both)");
    }
  }
  return out;
}

int Run(int argc, char** argv) {
  using namespace rdvo::preprocess;
  try {
    if (argc > 1) throw std::invalid_argument(std::string("unexpected argument '") + argv[1] + "'");
    if (FLAGS_merge_manifests) {
      if (FLAGS_out.empty()) throw std::invalid_argument("--merge-manifests needs --out DIR");
      const Manifest m = MergeTaskManifests(FLAGS_out);
      std::printf("merged %zu shards (%lld frames, %lld windows) into %s/manifest.json\n", m.shards.size(),
                  static_cast<long long>(m.total_frames()), static_cast<long long>(m.total_windows()),
                  FLAGS_out.c_str());
      return 0;
    }
    PreprocessOptions o;
    o.kitti_raw = FLAGS_kitti_raw;
    o.drives = SplitList(FLAGS_drives);
    o.depth_source = FLAGS_depth_source;
    o.kitti_odom = FLAGS_kitti_odom;
    o.sequences = SplitList(FLAGS_sequences);
    if (!o.kitti_raw.empty()) o.raw_cameras = ParseCameras(FLAGS_camera, true);
    if (!o.kitti_odom.empty()) o.odom_cameras = ParseCameras(FLAGS_camera == "02" ? "2" : FLAGS_camera, false);
    o.folder.images = FLAGS_images;
    o.folder.calib = FLAGS_calib;
    o.folder.calib_row = FLAGS_calib_row;
    o.folder.poses = FLAGS_poses;
    o.folder.pose_format = FLAGS_pose_format;
    o.folder.depth = FLAGS_depth;
    o.folder.name = FLAGS_name;
    o.out_dir = FLAGS_out;
    o.min_baseline = FLAGS_min_baseline;
    o.min_baseline_explicit = !gflags::GetCommandLineFlagInfoOrDie("min_baseline").is_default;
    o.min_flow_px = FLAGS_min_flow_px;
    o.seq_len = FLAGS_seq_len;
    o.stride = FLAGS_stride;
    o.window_sampling = ParseWindowSampling(FLAGS_window_sampling);
    o.height = FLAGS_height > 0 ? FLAGS_height : 128;
    o.width = FLAGS_width > 0 ? FLAGS_width : 416;
    o.compression_level = FLAGS_compression;
    o.shuffle = FLAGS_hdf5_shuffle;
    o.shard_size_mb = FLAGS_shard_size_mb;
    o.jobs = FLAGS_jobs;
    // --threads (0 = the cores) is the process's total: each of the --jobs drives gets its share.
    o.threads = std::max(1, rdvo::cli::RequestedThreads() / std::max(1, FLAGS_jobs));
    o.task_index = FLAGS_task_index;
    o.task_count = FLAGS_task_count;
    o.progress = FLAGS_progress;
    const PreprocessResult r = RunPreprocess(o);
    const bool per_frame = o.window_sampling == WindowSampling::kPerFrame;
    std::printf("%d shards written, %d reused; %lld source frames -> %lld %s, %lld windows%s in %.1f s; %s\n",
                r.shards_written, r.shards_skipped, static_cast<long long>(r.source_frames),
                static_cast<long long>(r.kept_frames), per_frame ? "stored frames" : "keyframes",
                static_cast<long long>(r.manifest.total_windows()), per_frame ? " (per-frame sampling)" : "",
                r.seconds, r.manifest_path.c_str());
    if (r.drives_skipped > 0)
      std::printf("%d drive(s) skipped (%s --seq-len %d)\n", r.drives_skipped,
                  per_frame ? "no per-frame window reaches" : "fewer keyframes than", o.seq_len);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo preprocess: error: %s\n", e.what());
    // _Exit, not return: after a failed write (disk full) HDF5 keeps the shard's temp file open (its
    // close fails too; the file itself is already removed) and its atexit clean-up then crashes.
    std::fflush(stdout);
    std::fflush(stderr);
    std::_Exit(1);
  }
}

}  // namespace

RDVO_REGISTER_COMMAND("preprocess", "Read KITTI raw/odometry/image folders, select 0.3 m keyframes, write HDF5 shards",
                      "rdvo preprocess (--kitti-raw ROOT [--drives LIST] [--camera 02|03|both] | --kitti-odom ROOT "
                      "[--sequences 00,01] | --images DIR --calib FILE [--poses FILE] [--depth DIR]) --out DIR "
                      "[--min-baseline 0.3] [--seq-len 10] [--stride 1] [--window-sampling keyframes|per-frame] "
                      "[--height 128 --width 416] [--jobs N] "
                      "[--task-index i --task-count n] | --merge-manifests --out DIR",
                      Run);
