#include "geometry/pose_io.h"

#include "common/atomic_file.h"

#include <Eigen/Geometry>
#include <Eigen/LU>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace rdvo::geometry {
namespace {

std::string Where(const std::string& path, int line) { return path + ":" + std::to_string(line) + ": "; }

int ExpectedCount(PoseFormat f) {
  switch (f) {
    case PoseFormat::kKitti: return 12;
    case PoseFormat::kKittiIndexed: return 13;
    case PoseFormat::kTum: return 8;
    default: return -1;
  }
}

// Splits a line into numbers; throws naming file:line on a token that is not a number.
std::vector<double> ParseNumbers(const std::string& text, const std::string& path, int line) {
  std::vector<double> values;
  std::istringstream in(text);
  std::string token;
  while (in >> token) {
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(token.c_str(), &end);
    if (end == token.c_str() || *end != '\0')
      throw std::runtime_error(Where(path, line) + "'" + token + "' is not a number");
    if (!std::isfinite(v)) throw std::runtime_error(Where(path, line) + "non-finite value '" + token + "'");
    values.push_back(v);
  }
  return values;
}

void CheckRotation(const Eigen::Matrix3d& R, const std::string& path, int line) {
  const double err = (R.transpose() * R - Eigen::Matrix3d::Identity()).norm();
  if (!(err <= kPoseOrthonormalityTolerance)) {
    std::ostringstream msg;
    msg << Where(path, line) << "rotation is not orthonormal (||R^T R - I||_F = " << err << " > "
        << kPoseOrthonormalityTolerance << ")";
    throw std::runtime_error(msg.str());
  }
  if (R.determinant() <= 0) throw std::runtime_error(Where(path, line) + "rotation has det(R) <= 0");
}

Eigen::Matrix4d FromRowMajor12(const double* v) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) T(r, c) = v[4 * r + c];
  return T;
}

void AppendNumber(std::string* s, double v) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%.17g", v);
  s->append(buf);
}

void AppendKittiRow(std::string* s, const Eigen::Matrix4d& T) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) {
      if (r || c) s->push_back(' ');
      AppendNumber(s, T(r, c));
    }
}

void CheckWritable(const std::vector<Eigen::Matrix4d>& poses, const std::string& path) {
  for (size_t i = 0; i < poses.size(); ++i)
    if (!poses[i].allFinite())
      throw std::invalid_argument(path + ": pose " + std::to_string(i) + " has non-finite entries");
}

}  // namespace

PoseFormat ParsePoseFormat(const std::string& name) {
  if (name == "auto") return PoseFormat::kAuto;
  if (name == "kitti") return PoseFormat::kKitti;
  if (name == "kitti13") return PoseFormat::kKittiIndexed;
  if (name == "tum") return PoseFormat::kTum;
  throw std::invalid_argument("unknown pose format '" + name + "' (expected auto|kitti|kitti13|tum)");
}

std::string ToString(PoseFormat format) {
  switch (format) {
    case PoseFormat::kAuto: return "auto";
    case PoseFormat::kKitti: return "kitti";
    case PoseFormat::kKittiIndexed: return "kitti13";
    case PoseFormat::kTum: return "tum";
  }
  return "?";
}

PoseFile ReadPoseFile(const std::string& path, PoseFormat format) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open pose file");
  PoseFile out;
  out.format = format;
  std::string text;
  int line = 0;
  while (std::getline(in, text)) {
    ++line;
    const size_t first = text.find_first_not_of(" \t\r");
    if (first == std::string::npos || text[first] == '#') continue;
    const std::vector<double> v = ParseNumbers(text, path, line);
    if (out.format == PoseFormat::kAuto) {
      if (v.size() == 12) out.format = PoseFormat::kKitti;
      else if (v.size() == 13) out.format = PoseFormat::kKittiIndexed;
      else if (v.size() == 8) out.format = PoseFormat::kTum;
      else
        throw std::runtime_error(Where(path, line) + "got " + std::to_string(v.size()) +
                                 " numbers; expected 12 (KITTI), 13 (KITTI with frame index) or 8 (TUM)");
    }
    const int expected = ExpectedCount(out.format);
    if (static_cast<int>(v.size()) != expected)
      throw std::runtime_error(Where(path, line) + "got " + std::to_string(v.size()) + " numbers; expected " +
                               std::to_string(expected) + " (" + ToString(out.format) + " format)");
    Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
    if (out.format == PoseFormat::kTum) {
      Eigen::Quaterniond q(v[7], v[4], v[5], v[6]);  // Eigen's constructor is (w, x, y, z)
      const double n = q.norm();
      if (!(std::abs(n - 1.0) <= kQuaternionNormTolerance))
        throw std::runtime_error(Where(path, line) + "quaternion norm " + std::to_string(n) + " is not 1");
      q.normalize();
      T.topLeftCorner<3, 3>() = q.toRotationMatrix();
      T.topRightCorner<3, 1>() = Eigen::Vector3d(v[1], v[2], v[3]);
      if (!out.timestamps.empty() && v[0] < out.timestamps.back())
        throw std::runtime_error(Where(path, line) + "timestamps decrease");
      out.timestamps.push_back(v[0]);
      out.frame_index.push_back(static_cast<int64_t>(out.T_world_cam.size()));
    } else {
      const double* m = v.data();
      if (out.format == PoseFormat::kKittiIndexed) {
        // Bounded before the cast (a huge value does not fit int64_t: undefined behaviour, found by
        // fuzz/pose_fuzz). 2^53: every integer below is exact in a double.
        if (v[0] < 0 || v[0] != std::floor(v[0]) || v[0] > 9007199254740992.0)
          throw std::runtime_error(Where(path, line) + "frame index " + std::to_string(v[0]) +
                                   " is not an integer in [0, 2^53]");
        const int64_t index = static_cast<int64_t>(v[0]);
        if (!out.frame_index.empty() && index <= out.frame_index.back())
          throw std::runtime_error(Where(path, line) + "frame index " + std::to_string(index) +
                                   " does not increase (previous " + std::to_string(out.frame_index.back()) + ")");
        out.frame_index.push_back(index);
        ++m;
      } else {
        out.frame_index.push_back(static_cast<int64_t>(out.T_world_cam.size()));
      }
      T = FromRowMajor12(m);
      CheckRotation(T.topLeftCorner<3, 3>(), path, line);
    }
    out.T_world_cam.push_back(T);
  }
  if (in.bad()) throw std::runtime_error(path + ": read error");
  if (out.T_world_cam.empty()) throw std::runtime_error(path + ": no poses in file");
  return out;
}

void WritePosesKitti(const std::string& path, const std::vector<Eigen::Matrix4d>& T_world_cam) {
  CheckWritable(T_world_cam, path);
  std::string s;
  for (const auto& T : T_world_cam) {
    AppendKittiRow(&s, T);
    s.push_back('\n');
  }
  files::WriteFileAtomic(path, s);
}

void WritePosesKittiIndexed(const std::string& path, const std::vector<Eigen::Matrix4d>& T_world_cam,
                            const std::vector<int64_t>& frame_index) {
  CheckWritable(T_world_cam, path);
  if (frame_index.size() != T_world_cam.size())
    throw std::invalid_argument(path + ": " + std::to_string(T_world_cam.size()) + " poses but " +
                                std::to_string(frame_index.size()) + " frame indices");
  std::string s;
  for (size_t i = 0; i < T_world_cam.size(); ++i) {
    s += std::to_string(frame_index[i]);
    s.push_back(' ');
    AppendKittiRow(&s, T_world_cam[i]);
    s.push_back('\n');
  }
  files::WriteFileAtomic(path, s);
}

void WritePosesTum(const std::string& path, const std::vector<Eigen::Matrix4d>& T_world_cam,
                   const std::vector<double>& timestamps) {
  CheckWritable(T_world_cam, path);
  if (timestamps.size() != T_world_cam.size())
    throw std::invalid_argument(path + ": " + std::to_string(T_world_cam.size()) + " poses but " +
                                std::to_string(timestamps.size()) + " timestamps");
  std::string s = "# timestamp tx ty tz qx qy qz qw\n";
  for (size_t i = 0; i < T_world_cam.size(); ++i) {
    const Eigen::Matrix3d R = T_world_cam[i].topLeftCorner<3, 3>();
    Eigen::Quaterniond q(R);
    q.normalize();
    if (q.w() < 0) q.coeffs() *= -1.0;
    const Eigen::Vector3d t = T_world_cam[i].topRightCorner<3, 1>();
    const double values[8] = {timestamps[i], t.x(), t.y(), t.z(), q.x(), q.y(), q.z(), q.w()};
    for (int k = 0; k < 8; ++k) {
      if (k) s.push_back(' ');
      AppendNumber(&s, values[k]);
    }
    s.push_back('\n');
  }
  files::WriteFileAtomic(path, s);
}

}  // namespace rdvo::geometry
