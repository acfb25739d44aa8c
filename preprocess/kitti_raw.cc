// KITTI raw OXTS/calibration/LiDAR helpers and the .npz reader (see kitti_raw.h).
#include "preprocess/kitti_raw.h"

#include <zip.h>

#include <Eigen/Geometry>

#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <regex>
#include <stdexcept>

#include "geometry/se3_eigen.h"
#include "preprocess/calib.h"

namespace rdvo::preprocess {
namespace {

Eigen::Matrix4d MakeT(const Eigen::Matrix3d& R, const Eigen::Vector3d& t) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = R;
  T.block<3, 1>(0, 3) = t;
  return T;
}

Eigen::Matrix4d ReadRigid(const KeyValueCalib& calib) {
  const Eigen::Matrix3d R = calib.GetMatrix3("R");
  const auto t = calib.Get("T", 3);
  if (geometry::OrthonormalityError(R) > 1e-4)
    throw std::runtime_error(calib.path() + ": R is not a rotation (||R^T R - I|| = " +
                             std::to_string(geometry::OrthonormalityError(R)) + ")");
  return MakeT(R, Eigen::Vector3d(t[0], t[1], t[2]));
}

}  // namespace

OxtsPacket ReadOxtsFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open OXTS file");
  std::string line;
  int lineno = 0;
  std::vector<double> v;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    if (!v.empty()) throw std::runtime_error(path + ":" + std::to_string(lineno) + ": more than one OXTS line");
    v = ParseNumbers(line, path, lineno);
    if (v.size() != 30)
      throw std::runtime_error(path + ":" + std::to_string(lineno) + ": expected 30 OXTS values, got " +
                               std::to_string(v.size()));
  }
  if (v.empty()) throw std::runtime_error(path + ": empty OXTS file");
  OxtsPacket p;
  p.lat = v[0];
  p.lon = v[1];
  p.alt = v[2];
  p.roll = v[3];
  p.pitch = v[4];
  p.yaw = v[5];
  p.vn = v[6];
  p.ve = v[7];
  p.vf = v[8];
  p.vl = v[9];
  p.vu = v[10];
  if (std::abs(p.lat) > 90 || std::abs(p.lon) > 180)
    throw std::runtime_error(path + ":" + std::to_string(lineno) + ": latitude/longitude out of range");
  p.values = std::move(v);
  return p;
}

std::vector<Eigen::Matrix4d> OxtsToPoses(const std::vector<OxtsPacket>& packets) {
  std::vector<Eigen::Matrix4d> poses;
  if (packets.empty()) return poses;
  constexpr double kEarthRadius = 6378137.0;
  const double scale = std::cos(packets[0].lat * M_PI / 180.0);
  Eigen::Matrix4d T_0_inv = Eigen::Matrix4d::Identity();
  for (size_t i = 0; i < packets.size(); ++i) {
    const OxtsPacket& p = packets[i];
    const Eigen::Vector3d t(scale * p.lon * M_PI * kEarthRadius / 180.0,
                            scale * kEarthRadius * std::log(std::tan((90.0 + p.lat) * M_PI / 360.0)), p.alt);
    const Eigen::Matrix3d Rx = Eigen::AngleAxisd(p.roll, Eigen::Vector3d::UnitX()).toRotationMatrix();
    const Eigen::Matrix3d Ry = Eigen::AngleAxisd(p.pitch, Eigen::Vector3d::UnitY()).toRotationMatrix();
    const Eigen::Matrix3d Rz = Eigen::AngleAxisd(p.yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    const Eigen::Matrix4d T = MakeT(Rz * Ry * Rx, t);
    if (i == 0) T_0_inv = geometry::SE3InverseEigen(T);
    poses.push_back(T_0_inv * T);
  }
  return poses;
}

KittiRawCalib ReadKittiRawCalib(const std::string& date_dir, int camera) {
  if (camera < 0 || camera > 3) throw std::invalid_argument("KITTI raw camera must be 0..3");
  const auto cam = KeyValueCalib::Read(date_dir + "/calib_cam_to_cam.txt");
  const auto imu_to_velo = KeyValueCalib::Read(date_dir + "/calib_imu_to_velo.txt");
  const auto velo_to_cam = KeyValueCalib::Read(date_dir + "/calib_velo_to_cam.txt");
  char key[32];
  std::snprintf(key, sizeof(key), "P_rect_%02d", camera);
  const Matrix34d P = cam.GetMatrix34(key);
  std::snprintf(key, sizeof(key), "S_rect_%02d", camera);
  const auto size = cam.Get(key, 2);
  const Eigen::Matrix3d R_rect = cam.GetMatrix3("R_rect_00");
  KittiRawCalib out;
  out.camera = camera;
  out.K = IntrinsicsOfP(P);
  out.width = static_cast<int>(std::lround(size[0]));
  out.height = static_cast<int>(std::lround(size[1]));
  const Eigen::Matrix4d T_velo_imu = ReadRigid(imu_to_velo);
  const Eigen::Matrix4d T_cam0_velo = ReadRigid(velo_to_cam);
  Eigen::Matrix4d T_rect0_cam0 = Eigen::Matrix4d::Identity();
  T_rect0_cam0.topLeftCorner<3, 3>() = R_rect;
  Eigen::Matrix4d T_camX_rect0 = Eigen::Matrix4d::Identity();
  T_camX_rect0.block<3, 1>(0, 3) = BaselineOfP(P);
  out.T_cam_velo = T_camX_rect0 * T_rect0_cam0 * T_cam0_velo;
  out.T_cam_imu = out.T_cam_velo * T_velo_imu;
  return out;
}

std::vector<Eigen::Vector3d> ReadVelodyneBin(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) throw std::runtime_error(path + ": cannot open Velodyne file");
  const auto bytes = static_cast<size_t>(in.tellg());
  if (bytes % (4 * sizeof(float)) != 0)
    throw std::runtime_error(path + ": size " + std::to_string(bytes) + " is not a multiple of 16 (x y z r float32)");
  std::vector<float> raw(bytes / sizeof(float));
  in.seekg(0);
  in.read(reinterpret_cast<char*>(raw.data()), static_cast<std::streamsize>(bytes));
  if (!in) throw std::runtime_error(path + ": read failed");
  std::vector<Eigen::Vector3d> points(raw.size() / 4);
  for (size_t i = 0; i < points.size(); ++i) points[i] = Eigen::Vector3d(raw[4 * i], raw[4 * i + 1], raw[4 * i + 2]);
  return points;
}

cv::Mat ProjectLidarToDepth(const std::vector<Eigen::Vector3d>& points_velo, const Eigen::Matrix4d& T_cam_velo,
                            const Eigen::Matrix3d& K, int width, int height, double min_depth) {
  cv::Mat depth(height, width, CV_32F, cv::Scalar(0));
  const Eigen::Matrix3d R = T_cam_velo.topLeftCorner<3, 3>();
  const Eigen::Vector3d t = T_cam_velo.block<3, 1>(0, 3);
  for (const auto& pv : points_velo) {
    const Eigen::Vector3d p = R * pv + t;
    if (!(p.z() > min_depth) || !p.allFinite()) continue;
    const Eigen::Vector3d q = K * p;
    const double u = q.x() / q.z(), v = q.y() / q.z();
    const long col = std::lround(u), row = std::lround(v);
    if (col < 0 || row < 0 || col >= width || row >= height) continue;
    float& d = depth.at<float>(static_cast<int>(row), static_cast<int>(col));
    const float z = static_cast<float>(p.z());
    if (d == 0.f || z < d) d = z;
  }
  return depth;
}

cv::Mat ResizeSparseDepth(const cv::Mat& depth, int width, int height) {
  if (depth.type() != CV_32F) throw std::invalid_argument("ResizeSparseDepth: depth must be CV_32F");
  cv::Mat out(height, width, CV_32F, cv::Scalar(0));
  const double sx = static_cast<double>(width) / depth.cols, sy = static_cast<double>(height) / depth.rows;
  for (int r = 0; r < depth.rows; ++r) {
    const float* src = depth.ptr<float>(r);
    const long row = std::lround((r + 0.5) * sy - 0.5);
    if (row < 0 || row >= height) continue;
    float* dst = out.ptr<float>(static_cast<int>(row));
    for (int c = 0; c < depth.cols; ++c) {
      const float z = src[c];
      if (!(z > 0) || !std::isfinite(z)) continue;
      const long col = std::lround((c + 0.5) * sx - 0.5);
      if (col < 0 || col >= width) continue;
      if (dst[col] == 0.f || z < dst[col]) dst[col] = z;
    }
  }
  return out;
}

cv::Mat ReadNpzArray(const std::string& path, const std::string& array_name) {
  int err = 0;
  zip_t* archive = zip_open(path.c_str(), ZIP_RDONLY, &err);
  if (!archive) {
    zip_error_t error;
    zip_error_init_with_code(&error, err);
    const std::string msg = zip_error_strerror(&error);
    zip_error_fini(&error);
    throw std::runtime_error(path + ": cannot open .npz (zip): " + msg);
  }
  struct Closer {
    zip_t* a;
    ~Closer() { zip_discard(a); }
  } closer{archive};
  const std::string member = array_name + ".npy";
  zip_stat_t st;
  zip_stat_init(&st);
  if (zip_stat(archive, member.c_str(), 0, &st) != 0 || !(st.valid & ZIP_STAT_SIZE))
    throw std::runtime_error(path + ": no array '" + array_name + "' in the .npz");
  std::vector<char> buf(st.size);
  zip_file_t* f = zip_fopen(archive, member.c_str(), 0);
  if (!f) throw std::runtime_error(path + ": cannot open member " + member + ": " + zip_strerror(archive));
  const zip_int64_t n = zip_fread(f, buf.data(), buf.size());
  zip_fclose(f);
  if (n != static_cast<zip_int64_t>(buf.size())) throw std::runtime_error(path + ": short read of member " + member);
  const std::string where = path + ": " + member + ": ";
  if (buf.size() < 10 || std::memcmp(buf.data(), "\x93NUMPY", 6) != 0)
    throw std::runtime_error(where + "not a .npy array (bad magic)");
  const int major = static_cast<unsigned char>(buf[6]);
  size_t header_len = 0, header_start = 0;
  if (major == 1) {
    header_len = static_cast<unsigned char>(buf[8]) | (static_cast<unsigned char>(buf[9]) << 8);
    header_start = 10;
  } else if (major == 2 || major == 3) {
    if (buf.size() < 12) throw std::runtime_error(where + "truncated header");
    header_len = 0;
    for (int i = 0; i < 4; ++i) header_len |= static_cast<size_t>(static_cast<unsigned char>(buf[8 + i])) << (8 * i);
    header_start = 12;
  } else {
    throw std::runtime_error(where + "unsupported .npy version " + std::to_string(major));
  }
  if (header_start + header_len > buf.size()) throw std::runtime_error(where + "truncated header");
  const std::string header(buf.data() + header_start, header_len);
  std::smatch m;
  if (!std::regex_search(header, m, std::regex("'descr'\\s*:\\s*'([^']*)'")))
    throw std::runtime_error(where + "header lacks 'descr'");
  const std::string descr = m[1];
  if (std::regex_search(header, std::regex("'fortran_order'\\s*:\\s*True")))
    throw std::runtime_error(where + "Fortran-order arrays are not supported");
  if (!std::regex_search(header, m, std::regex("'shape'\\s*:\\s*\\(\\s*(\\d+)\\s*,\\s*(\\d+)\\s*,?\\s*\\)")))
    throw std::runtime_error(where + "expected a 2-D array shape in the header: " + header);
  const int rows = std::stoi(m[1]), cols = std::stoi(m[2]);
  const char* data = buf.data() + header_start + header_len;
  const size_t avail = buf.size() - header_start - header_len;
  cv::Mat out(rows, cols, CV_32F);
  const size_t count = static_cast<size_t>(rows) * cols;
  auto need = [&](size_t elem) {
    if (avail < count * elem) throw std::runtime_error(where + "data shorter than its shape");
  };
  if (descr == "<f4") {
    need(4);
    std::memcpy(out.data, data, count * 4);
  } else if (descr == "<f8") {
    need(8);
    for (size_t i = 0; i < count; ++i) {
      double v;
      std::memcpy(&v, data + 8 * i, 8);
      out.ptr<float>()[i] = static_cast<float>(v);
    }
  } else if (descr == "<u2") {
    need(2);
    for (size_t i = 0; i < count; ++i) {
      uint16_t v;
      std::memcpy(&v, data + 2 * i, 2);
      out.ptr<float>()[i] = static_cast<float>(v);
    }
  } else {
    throw std::runtime_error(where + "unsupported dtype '" + descr + "' (expected <f4, <f8 or <u2)");
  }
  return out;
}

}  // namespace rdvo::preprocess
