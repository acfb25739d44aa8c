// Calibration and timestamp readers (see calib.h).
#include "preprocess/calib.h"

#include <Eigen/LU>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace rdvo::preprocess {
namespace {

std::string Where(const std::string& file, int line) { return file + ":" + std::to_string(line) + ": "; }

std::string Trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}

int64_t DaysFromCivil(int64_t y, unsigned m, unsigned d) {
  y -= m <= 2;
  const int64_t era = (y >= 0 ? y : y - 399) / 400;
  const unsigned yoe = static_cast<unsigned>(y - era * 400);
  const unsigned doy = (153 * (m + (m > 2 ? -3 : 9)) + 2) / 5 + d - 1;
  const unsigned doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
  return era * 146097 + static_cast<int64_t>(doe) - 719468;
}

}  // namespace

std::vector<double> ParseNumbers(const std::string& text, const std::string& file, int line) {
  std::istringstream in(text);
  std::string tok;
  std::vector<double> out;
  while (in >> tok) {
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(tok.c_str(), &end);
    if (end == tok.c_str() || *end != '\0')
      throw std::runtime_error(Where(file, line) + "'" + tok + "' is not a number");
    if (!std::isfinite(v) || errno == ERANGE)
      throw std::runtime_error(Where(file, line) + "'" + tok + "' is not a finite number");
    out.push_back(v);
  }
  return out;
}

KeyValueCalib KeyValueCalib::Read(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open calibration file");
  KeyValueCalib calib;
  calib.path_ = path;
  std::string raw;
  int line = 0;
  while (std::getline(in, raw)) {
    ++line;
    const std::string text = Trim(raw);
    if (text.empty() || text[0] == '#') continue;
    const auto colon = text.find(':');
    if (colon == std::string::npos || colon == 0)
      throw std::runtime_error(Where(path, line) + "expected 'key: values', got '" + text + "'");
    const std::string key = Trim(text.substr(0, colon));
    CalibEntry entry;
    entry.line = line;
    const std::string value = text.substr(colon + 1);
    if (key == "calib_time") {
      entry.numeric = false;
    } else {
      entry.values = ParseNumbers(value, path, line);
    }
    if (calib.entries_.count(key)) throw std::runtime_error(Where(path, line) + "duplicate key '" + key + "'");
    calib.entries_[key] = entry;
  }
  return calib;
}

std::vector<double> KeyValueCalib::Get(const std::string& key, size_t count) const {
  const auto it = entries_.find(key);
  if (it == entries_.end()) throw std::runtime_error(path_ + ": missing key '" + key + "'");
  if (it->second.values.size() != count)
    throw std::runtime_error(Where(path_, it->second.line) + "key '" + key + "' has " +
                             std::to_string(it->second.values.size()) + " numbers, expected " + std::to_string(count));
  return it->second.values;
}

Eigen::Matrix3d KeyValueCalib::GetMatrix3(const std::string& key) const {
  const auto v = Get(key, 9);
  Eigen::Matrix3d M;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) M(r, c) = v[r * 3 + c];
  return M;
}

Matrix34d KeyValueCalib::GetMatrix34(const std::string& key) const {
  const auto v = Get(key, 12);
  Matrix34d M;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) M(r, c) = v[r * 4 + c];
  return M;
}

FolderCalib ReadFolderCalib(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open calibration file");
  FolderCalib calib;
  std::string raw;
  int line = 0;
  while (std::getline(in, raw)) {
    ++line;
    std::string text = Trim(raw);
    if (text.empty() || text[0] == '#') continue;
    std::string key;
    std::istringstream first(text);
    std::string tok;
    first >> tok;
    if (!tok.empty() && tok.back() == ':') {
      key = tok.substr(0, tok.size() - 1);
      text = text.substr(text.find(':') + 1);
    } else if (text.find(':') != std::string::npos) {
      const auto colon = text.find(':');
      key = Trim(text.substr(0, colon));
      text = text.substr(colon + 1);
    }
    if (key.rfind("Tr", 0) == 0 || key == "calib_time" || key == "corner_dist") continue;
    const auto v = ParseNumbers(text, path, line);
    Matrix34d P = Matrix34d::Zero();
    if (v.size() == 12) {
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) P(r, c) = v[r * 4 + c];
    } else if (v.size() == 9) {
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c) P(r, c) = v[r * 3 + c];
    } else if (v.size() == 4) {
      P(0, 0) = v[0];
      P(1, 1) = v[1];
      P(0, 2) = v[2];
      P(1, 2) = v[3];
      P(2, 2) = 1;
    } else {
      throw std::runtime_error(Where(path, line) + "expected 12 (3x4 P), 9 (3x3 K) or 4 (fx fy cx cy) numbers, got " +
                               std::to_string(v.size()));
    }
    if (!(P(0, 0) > 0) || !(P(1, 1) > 0) || std::abs(P(2, 2) - 1.0) > 1e-6)
      throw std::runtime_error(Where(path, line) + "not a pinhole projection (need fx > 0, fy > 0, P[2][2] = 1)");
    calib.P.push_back(P);
    calib.keys.push_back(key);
    calib.lines.push_back(line);
  }
  if (calib.P.empty()) throw std::runtime_error(path + ": no camera matrix found");
  return calib;
}

Eigen::Matrix3d IntrinsicsOfP(const Matrix34d& P) { return P.leftCols<3>(); }

Eigen::Vector3d BaselineOfP(const Matrix34d& P) {
  const Eigen::Matrix3d K = P.leftCols<3>();
  return K.inverse() * P.col(3);
}

Eigen::Matrix4d RefFromRectifiedCam(const Matrix34d& P) {
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.block<3, 1>(0, 3) = -BaselineOfP(P);
  return T;
}

double ParseKittiTimestamp(const std::string& text, const std::string& file, int line) {
  int y, mo, d, h, mi;
  char frac[32] = {0};
  int sec = 0;
  const std::string t = Trim(text);
  if (std::sscanf(t.c_str(), "%d-%d-%d %d:%d:%d.%31[0-9]", &y, &mo, &d, &h, &mi, &sec, frac) < 6 || mo < 1 ||
      mo > 12 || d < 1 || d > 31 || h < 0 || h > 23 || mi < 0 || mi > 59 || sec < 0 || sec > 60)
    throw std::runtime_error(Where(file, line) + "expected 'YYYY-MM-DD HH:MM:SS.fffffffff', got '" + t + "'");
  double fraction = 0, scale = 0.1;
  for (const char* p = frac; *p; ++p, scale *= 0.1) fraction += (*p - '0') * scale;
  const int64_t days = DaysFromCivil(y, mo, d);
  return static_cast<double>(days * 86400 + h * 3600 + mi * 60 + sec) + fraction;
}

std::vector<double> ReadKittiTimestamps(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open timestamps file");
  std::vector<double> out;
  std::string raw;
  int line = 0;
  while (std::getline(in, raw)) {
    ++line;
    if (Trim(raw).empty()) continue;
    out.push_back(ParseKittiTimestamp(raw, path, line));
  }
  return out;
}

std::vector<double> ReadTimesTxt(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open times file");
  std::vector<double> out;
  std::string raw;
  int line = 0;
  while (std::getline(in, raw)) {
    ++line;
    if (Trim(raw).empty()) continue;
    const auto v = ParseNumbers(raw, path, line);
    if (v.size() != 1) throw std::runtime_error(Where(path, line) + "expected one number (seconds)");
    out.push_back(v[0]);
  }
  return out;
}

}  // namespace rdvo::preprocess
