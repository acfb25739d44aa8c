// The three readers (see source.h).
#include "preprocess/source.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <zlib.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <stdexcept>

#include "geometry/pose_io.h"
#include "geometry/se3_eigen.h"
#include "preprocess/area_resize.h"
#include "preprocess/calib.h"
#include "preprocess/kitti_raw.h"

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;

// ".PNG" -> ".png".
std::string LowerExtension(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  return ext;
}

bool AllDigits(const std::string& s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; });
}

std::string Relative(const fs::path& p, const fs::path& root) {
  return fs::path(p).lexically_normal().lexically_relative(fs::path(root).lexically_normal()).string();
}

// A PNG's size and whether it is 8-bit gray, from its IHDR chunk (signature, length 13, type and CRC
// checked), without decoding it: the probe of a drive's first frame used to decode the whole image (3 ms
// of a KITTI drive's fixed cost). False when the file does not start with a valid IHDR (the caller then
// decodes it, which names the error).
bool PngHeader(const std::string& path, int* width, int* height, bool* gray8) {
  unsigned char b[33];
  std::ifstream in(path, std::ios::binary);
  if (!in.read(reinterpret_cast<char*>(b), sizeof(b))) return false;
  static const unsigned char kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  auto be32 = [&](int at) {
    return (uint32_t{b[at]} << 24) | (uint32_t{b[at + 1]} << 16) | (uint32_t{b[at + 2]} << 8) | uint32_t{b[at + 3]};
  };
  if (std::memcmp(b, kSignature, 8) != 0 || be32(8) != 13 || std::memcmp(b + 12, "IHDR", 4) != 0) return false;
  if (crc32(crc32(0L, Z_NULL, 0), b + 12, 17) != be32(29)) return false;
  const uint32_t w = be32(16), h = be32(20);
  if (w == 0 || h == 0 || w > (1u << 30) || h > (1u << 30)) return false;
  *width = static_cast<int>(w);
  *height = static_cast<int>(h);
  *gray8 = b[24] == 8 && b[25] == 0;  // bit depth 8, colour type 0 (gray, no alpha)
  return true;
}

void ProbeSize(DriveSource* drive) {
  if (drive->frames.empty()) return;
  const std::string& path = drive->frames.front().image_path;
  const bool png = LowerExtension(path) == ".png";
  int cols = 0, rows = 0;
  bool gray8 = false;
  if (!png || !PngHeader(path, &cols, &rows, &gray8)) {
    const cv::Mat im = cv::imread(path, cv::IMREAD_UNCHANGED);
    if (im.empty()) throw std::runtime_error(path + ": cannot decode image");
    cols = im.cols;
    rows = im.rows;
    gray8 = png && im.type() == CV_8UC1;
  }
  if (drive->width > 0 && (cols != drive->width || rows != drive->height))
    throw std::runtime_error(path + ": image is " + std::to_string(cols) + "x" + std::to_string(rows) +
                             " but the calibration says " + std::to_string(drive->width) + "x" +
                             std::to_string(drive->height));
  drive->width = cols;
  drive->height = rows;
  drive->gray = gray8;
}

std::vector<std::string> SubdirsSorted(const fs::path& dir) {
  std::vector<std::string> out;
  if (!fs::is_directory(dir)) return out;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_directory()) out.push_back(e.path().filename().string());
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

std::vector<std::pair<int64_t, std::string>> ListIndexedFiles(const std::string& dir,
                                                               const std::vector<std::string>& exts,
                                                               const std::string& what) {
  if (!fs::is_directory(dir)) throw std::runtime_error(dir + ": " + what + " folder does not exist");
  std::vector<std::pair<int64_t, std::string>> out;
  std::set<int64_t> seen;
  for (const auto& e : fs::directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    const std::string ext = LowerExtension(e.path());
    if (std::find(exts.begin(), exts.end(), ext) == exts.end()) continue;
    const std::string stem = e.path().stem().string();
    if (!AllDigits(stem))
      throw std::runtime_error(e.path().string() + ": file name is not a frame number (expected e.g. 000042" + ext + ")");
    const int64_t index = std::stoll(stem);
    if (!seen.insert(index).second)
      throw std::runtime_error(e.path().string() + ": frame number " + std::to_string(index) + " appears twice in " + dir);
    out.emplace_back(index, e.path().string());
  }
  std::sort(out.begin(), out.end());
  if (out.empty()) throw std::runtime_error(dir + ": no " + what + " files");
  return out;
}

std::vector<std::pair<int64_t, std::string>> ListIndexedImages(const std::string& dir) {
  return ListIndexedFiles(dir, {".png", ".jpg", ".jpeg"}, "image");
}

namespace {

// Cross-checks that `files` has exactly the frame numbers of `frames`.
void CheckSameFrames(const std::vector<std::pair<int64_t, std::string>>& images,
                     const std::vector<std::pair<int64_t, std::string>>& files, const std::string& image_dir,
                     const std::string& other_dir) {
  if (images.size() != files.size())
    throw std::runtime_error(other_dir + ": " + std::to_string(files.size()) + " files but " + image_dir + " has " +
                             std::to_string(images.size()) + " images");
  for (size_t i = 0; i < images.size(); ++i)
    if (images[i].first != files[i].first)
      throw std::runtime_error(other_dir + ": frame numbers differ from " + image_dir + " (first mismatch: " +
                               files[i].second + " vs " + images[i].second + ")");
}

Eigen::Matrix4d NanPose() {
  return Eigen::Matrix4d::Constant(std::numeric_limits<double>::quiet_NaN());
}

}  // namespace

std::vector<DriveSource> ListKittiRaw(const KittiRawReaderOptions& options) {
  const fs::path root = options.root;
  if (!fs::is_directory(root)) throw std::runtime_error(options.root + ": KITTI raw root does not exist");
  std::vector<std::pair<std::string, std::string>> drives;
  for (const auto& date : SubdirsSorted(root))
    for (const auto& drive : SubdirsSorted(root / date))
      if (drive.rfind(date + "_drive_", 0) == 0) drives.emplace_back(date, drive);
  if (!options.drives.empty()) {
    std::vector<std::pair<std::string, std::string>> chosen;
    for (const auto& want : options.drives) {
      bool found = false;
      for (const auto& d : drives)
        if (d.second == want || d.first + "/" + d.second == want ||
            d.second.find("_drive_" + want + "_") != std::string::npos) {
          chosen.push_back(d);
          found = true;
        }
      if (!found) throw std::runtime_error(options.root + ": drive '" + want + "' not found");
    }
    std::sort(chosen.begin(), chosen.end());
    chosen.erase(std::unique(chosen.begin(), chosen.end()), chosen.end());
    drives = chosen;
  }
  if (drives.empty()) throw std::runtime_error(options.root + ": no <date>/<date>_drive_XXXX_sync folders");
  if (options.depth != "auto" && options.depth != "none" && options.depth != "velodyne" && options.depth != "npz")
    throw std::invalid_argument("depth source must be auto|none|velodyne|npz (got '" + options.depth + "')");
  std::vector<DriveSource> out;
  for (const auto& [date, drive_name] : drives) {
    const fs::path drive_dir = root / date / drive_name;
    const auto oxts = ListIndexedFiles((drive_dir / "oxts" / "data").string(), {".txt"}, "OXTS");
    const auto stamps = ReadKittiTimestamps((drive_dir / "oxts" / "timestamps.txt").string());
    std::vector<OxtsPacket> packets;
    for (const auto& [index, path] : oxts) packets.push_back(ReadOxtsFile(path));
    const auto T_w_imu = OxtsToPoses(packets);
    for (const int camera : options.cameras) {
      char cam[16];
      std::snprintf(cam, sizeof(cam), "image_%02d", camera);
      const fs::path image_dir = drive_dir / cam / "data";
      const auto images = ListIndexedImages(image_dir.string());
      CheckSameFrames(images, oxts, image_dir.string(), (drive_dir / "oxts" / "data").string());
      if (static_cast<int64_t>(stamps.size()) <= images.back().first)
        throw std::runtime_error((drive_dir / "oxts" / "timestamps.txt").string() + ": " +
                                 std::to_string(stamps.size()) + " lines, but frame " +
                                 std::to_string(images.back().first) + " exists");
      const KittiRawCalib calib = ReadKittiRawCalib((root / date).string(), camera);
      const Eigen::Matrix4d T_imu_cam = geometry::SE3InverseEigen(calib.T_cam_imu);
      DriveSource d;
      d.name = drive_name + "/" + cam;
      d.K = calib.K;
      d.width = calib.width;
      d.height = calib.height;
      d.T_cam_velo = calib.T_cam_velo;
      const fs::path velo_dir = drive_dir / "velodyne_points" / "data";
      const fs::path npz_dir = drive_dir / "proj_depth" / "velodyne" / cam;
      std::string kind = options.depth;
      if (kind == "auto") kind = fs::is_directory(velo_dir) ? "velodyne" : fs::is_directory(npz_dir) ? "npz" : "none";
      std::vector<std::pair<int64_t, std::string>> depth_files;
      if (kind == "velodyne") {
        d.depth_kind = DepthKind::kVelodyne;
        depth_files = ListIndexedFiles(velo_dir.string(), {".bin"}, "Velodyne");
        CheckSameFrames(images, depth_files, image_dir.string(), velo_dir.string());
      } else if (kind == "npz") {
        d.depth_kind = DepthKind::kNpz;
        depth_files = ListIndexedFiles(npz_dir.string(), {".npz"}, "npz depth");
        CheckSameFrames(images, depth_files, image_dir.string(), npz_dir.string());
      }
      for (size_t i = 0; i < images.size(); ++i) {
        SourceFrame f;
        f.index = images[i].first;
        f.image_path = images[i].second;
        f.name = Relative(images[i].second, root);
        f.timestamp = stamps[f.index];
        f.T_world_cam = T_w_imu[i] * T_imu_cam;
        if (!depth_files.empty()) f.depth_path = depth_files[i].second;
        d.frames.push_back(std::move(f));
      }
      ProbeSize(&d);
      out.push_back(std::move(d));
    }
  }
  return out;
}

std::vector<DriveSource> ListKittiOdom(const KittiOdomReaderOptions& options) {
  const fs::path root = options.root;
  const fs::path seq_root = root / "sequences";
  if (!fs::is_directory(seq_root)) throw std::runtime_error(options.root + ": no sequences/ folder (KITTI odometry layout)");
  std::vector<std::string> sequences = options.sequences;
  if (sequences.empty()) sequences = SubdirsSorted(seq_root);
  std::sort(sequences.begin(), sequences.end());
  std::vector<DriveSource> out;
  for (const auto& seq : sequences) {
    const fs::path seq_dir = seq_root / seq;
    if (!fs::is_directory(seq_dir)) throw std::runtime_error(seq_dir.string() + ": sequence folder does not exist");
    const auto calib = KeyValueCalib::Read((seq_dir / "calib.txt").string());
    const Matrix34d P0 = calib.GetMatrix34("P0");
    const fs::path pose_path = root / "poses" / (seq + ".txt");
    geometry::PoseFile poses;
    const bool has_poses = fs::is_regular_file(pose_path);
    if (has_poses) poses = geometry::ReadPoseFile(pose_path.string(), geometry::PoseFormat::kKitti);
    std::vector<double> times;
    if (fs::is_regular_file(seq_dir / "times.txt")) times = ReadTimesTxt((seq_dir / "times.txt").string());
    for (const int camera : options.cameras) {
      if (camera < 0 || camera > 3) throw std::invalid_argument("KITTI odometry camera must be 0..3");
      const std::string cam = "image_" + std::to_string(camera);
      const fs::path image_dir = seq_dir / cam;
      const auto images = ListIndexedImages(image_dir.string());
      const Matrix34d P = calib.GetMatrix34("P" + std::to_string(camera));
      // T_cam0_camX from the baselines of P0 and PX.
      Eigen::Matrix4d T_cam0_cam = Eigen::Matrix4d::Identity();
      T_cam0_cam.block<3, 1>(0, 3) = BaselineOfP(P0) - BaselineOfP(P);
      DriveSource d;
      d.name = seq + "/" + cam;
      d.K = IntrinsicsOfP(P);
      d.has_poses = has_poses;
      if (has_poses && poses.size() != images.size())
        throw std::runtime_error(pose_path.string() + ": " + std::to_string(poses.size()) + " poses but " +
                                 image_dir.string() + " has " + std::to_string(images.size()) + " images");
      if (!times.empty() && times.size() != images.size())
        throw std::runtime_error((seq_dir / "times.txt").string() + ": " + std::to_string(times.size()) +
                                 " lines but " + image_dir.string() + " has " + std::to_string(images.size()) + " images");
      // Optional dense depth GT for the left colour camera: sequences/NN/depth/*.png (uint16 metres*256),
      // the layout `rdvo synth` writes. Not part of KITTI odometry itself.
      std::vector<std::pair<int64_t, std::string>> depth_files;
      if (camera == 2 && fs::is_directory(seq_dir / "depth")) {
        depth_files = ListIndexedImages((seq_dir / "depth").string());
        if (depth_files.size() != images.size())
          throw std::runtime_error((seq_dir / "depth").string() + " has " + std::to_string(depth_files.size()) +
                                   " depth maps but " + image_dir.string() + " has " +
                                   std::to_string(images.size()) + " images");
        d.depth_kind = DepthKind::kPng16;
      }
      for (size_t i = 0; i < images.size(); ++i) {
        if (images[i].first != static_cast<int64_t>(i))
          throw std::runtime_error(images[i].second + ": frame numbers of " + image_dir.string() +
                                   " are not 0, 1, 2, ... (frame " + std::to_string(i) + " missing)");
        SourceFrame f;
        f.index = images[i].first;
        f.image_path = images[i].second;
        if (!depth_files.empty()) {
          if (depth_files[i].first != images[i].first)
            throw std::runtime_error(depth_files[i].second + ": depth frame number differs from image " +
                                     images[i].second);
          f.depth_path = depth_files[i].second;
        }
        f.name = Relative(images[i].second, root);
        f.timestamp = times.empty() ? std::numeric_limits<double>::quiet_NaN() : times[i];
        f.T_world_cam = has_poses ? Eigen::Matrix4d(poses.T_world_cam[i] * T_cam0_cam) : NanPose();
        d.frames.push_back(std::move(f));
      }
      ProbeSize(&d);
      out.push_back(std::move(d));
    }
  }
  return out;
}

DriveSource ReadFolder(const FolderReaderOptions& options) {
  const fs::path image_dir = fs::path(options.images).lexically_normal();
  const auto images = ListIndexedImages(image_dir.string());
  const FolderCalib calib = ReadFolderCalib(options.calib);
  if (options.calib_row < 0 || options.calib_row >= static_cast<int>(calib.P.size()))
    throw std::runtime_error(options.calib + ": camera line " + std::to_string(options.calib_row) +
                             " requested but the file has " + std::to_string(calib.P.size()));
  const Matrix34d& P = calib.P[options.calib_row];
  Eigen::Matrix4d T_cam0_cam = Eigen::Matrix4d::Identity();
  T_cam0_cam.block<3, 1>(0, 3) = BaselineOfP(calib.P[0]) - BaselineOfP(P);
  DriveSource d;
  fs::path clean = image_dir;
  if (clean.filename().empty()) clean = clean.parent_path();
  d.name = options.name.empty() ? (clean.parent_path().filename() / clean.filename()).string() : options.name;
  d.K = IntrinsicsOfP(P);
  d.has_poses = !options.poses.empty();
  geometry::PoseFile poses;
  if (d.has_poses) {
    poses = geometry::ReadPoseFile(options.poses, geometry::ParsePoseFormat(options.pose_format));
    if (poses.size() != images.size())
      throw std::runtime_error(options.poses + ": " + std::to_string(poses.size()) + " poses but " +
                               image_dir.string() + " has " + std::to_string(images.size()) + " images");
    // KITTI-13 lines carry the frame number: it must be the image's (poses pair with images by it).
    if (poses.format == geometry::PoseFormat::kKittiIndexed)
      for (size_t i = 0; i < images.size(); ++i)
        if (poses.frame_index[i] != images[i].first)
          throw std::runtime_error(options.poses + ": pose " + std::to_string(i) + " is for frame " +
                                   std::to_string(poses.frame_index[i]) + " but image " + std::to_string(i) +
                                   " of " + image_dir.string() + " is frame " + std::to_string(images[i].first) +
                                   " (" + images[i].second + ")");
  }
  std::vector<std::pair<int64_t, std::string>> depth_files;
  if (!options.depth.empty()) {
    d.depth_kind = DepthKind::kPng16;
    depth_files = ListIndexedFiles(options.depth, {".png"}, "depth PNG");
    CheckSameFrames(images, depth_files, image_dir.string(), options.depth);
  }
  const fs::path root = clean.parent_path();
  for (size_t i = 0; i < images.size(); ++i) {
    SourceFrame f;
    f.index = images[i].first;
    f.image_path = images[i].second;
    f.name = Relative(images[i].second, root);
    f.timestamp = (d.has_poses && !poses.timestamps.empty()) ? poses.timestamps[i]
                                                              : std::numeric_limits<double>::quiet_NaN();
    f.T_world_cam = d.has_poses ? Eigen::Matrix4d(poses.T_world_cam[i] * T_cam0_cam) : NanPose();
    if (!depth_files.empty()) f.depth_path = depth_files[i].second;
    d.frames.push_back(std::move(f));
  }
  ProbeSize(&d);
  return d;
}

namespace {

// The frame's pixels as cheaply as they decode: an 8-bit PNG as stored (1 channel gray, BGR or BGRA:
// resizing before the channel conversion is exact, as INTER_AREA works per channel, and 3x cheaper for
// gray); anything else (JPEG with its EXIF orientation, 16-bit PNG, ...) through OpenCV's colour decode.
cv::Mat DecodeStored(const DriveSource& drive, const SourceFrame& frame) {
  cv::Mat m;
  if (LowerExtension(frame.image_path) == ".png") m = cv::imread(frame.image_path, cv::IMREAD_UNCHANGED);
  if (m.empty() || m.depth() != CV_8U || (m.channels() != 1 && m.channels() != 3 && m.channels() != 4))
    m = cv::imread(frame.image_path, cv::IMREAD_COLOR);
  if (m.empty()) throw std::runtime_error(frame.image_path + ": cannot decode image");
  if (m.cols != drive.width || m.rows != drive.height)
    throw std::runtime_error(frame.image_path + ": image is " + std::to_string(m.cols) + "x" +
                             std::to_string(m.rows) + ", the drive's other frames are " +
                             std::to_string(drive.width) + "x" + std::to_string(drive.height));
  return m;
}

// Gray, BGR or BGRA → RGB (alpha dropped, as IMREAD_COLOR does).
cv::Mat ToRgb(const cv::Mat& m) {
  static constexpr int kCode[] = {0, cv::COLOR_GRAY2RGB, 0, cv::COLOR_BGR2RGB, cv::COLOR_BGRA2RGB};
  cv::Mat rgb;
  cv::cvtColor(m, rgb, kCode[m.channels()]);
  return rgb;
}

}  // namespace

cv::Mat LoadFrameImage(const DriveSource& drive, const SourceFrame& frame) { return ToRgb(DecodeStored(drive, frame)); }

cv::Mat LoadFrameImageResized(const DriveSource& drive, const SourceFrame& frame, int width, int height,
                              bool keep_gray) {
  const cv::Mat stored = DecodeStored(drive, frame);
  const bool gray = keep_gray && stored.channels() == 1;
  if (stored.cols == width && stored.rows == height) return gray ? stored : ToRgb(stored);
  const cv::Mat resized = ResizeArea(stored, width, height);  // = cv::resize(INTER_AREA), faster (area_resize.h)
  return gray ? resized : ToRgb(resized);
}

cv::Mat DecodeFrameOnly(const DriveSource& drive, const SourceFrame& frame) { return DecodeStored(drive, frame); }

cv::Mat LoadFrameDepth(const DriveSource& drive, const SourceFrame& frame, int width, int height,
                       const Eigen::Matrix3d& K_out) {
  switch (drive.depth_kind) {
    case DepthKind::kNone:
      return {};
    case DepthKind::kVelodyne:
      return ProjectLidarToDepth(ReadVelodyneBin(frame.depth_path), drive.T_cam_velo, K_out, width, height);
    case DepthKind::kNpz: {
      const cv::Mat src = ReadNpzArray(frame.depth_path, "velodyne_depth");
      if (src.cols != drive.width || src.rows != drive.height)
        throw std::runtime_error(frame.depth_path + ": depth is " + std::to_string(src.cols) + "x" +
                                 std::to_string(src.rows) + ", images are " + std::to_string(drive.width) + "x" +
                                 std::to_string(drive.height));
      return ResizeSparseDepth(src, width, height);
    }
    case DepthKind::kPng16: {
      const cv::Mat raw = cv::imread(frame.depth_path, cv::IMREAD_ANYDEPTH);
      if (raw.empty() || raw.type() != CV_16U)
        throw std::runtime_error(frame.depth_path + ": not a uint16 depth PNG (metres*256)");
      if (raw.cols != drive.width || raw.rows != drive.height)
        throw std::runtime_error(frame.depth_path + ": depth size differs from the images");
      cv::Mat metres;
      raw.convertTo(metres, CV_32F, 1.0 / 256.0);
      return ResizeSparseDepth(metres, width, height);
    }
  }
  return {};
}

}  // namespace rdvo::preprocess
