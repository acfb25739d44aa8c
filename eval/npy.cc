#include "eval/npy.h"


#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>

namespace rdvo::eval {
namespace {

constexpr char kMagic[] = "\x93NUMPY";

size_t DtypeSize(const std::string& d, const std::string& where) {
  if (d.size() < 3) throw std::runtime_error(where + ": unsupported dtype '" + d + "'");
  if (d[0] == '>') throw std::runtime_error(where + ": big-endian dtype '" + d + "' is not supported");
  const char kind = d[1];
  if (kind != 'f' && kind != 'i' && kind != 'u')
    throw std::runtime_error(where + ": unsupported dtype '" + d + "' (need float or integer)");
  const int n = std::atoi(d.c_str() + 2);
  if (n != 1 && n != 2 && n != 4 && n != 8) throw std::runtime_error(where + ": unsupported dtype '" + d + "'");
  if (kind == 'f' && n < 4) throw std::runtime_error(where + ": unsupported dtype '" + d + "'");
  return static_cast<size_t>(n);
}

template <typename T>
void Convert(const std::vector<char>& data, std::vector<double>* out) {
  const size_t n = data.size() / sizeof(T);
  out->resize(n);
  for (size_t i = 0; i < n; ++i) {
    T v;
    std::memcpy(&v, data.data() + i * sizeof(T), sizeof(T));
    (*out)[i] = static_cast<double>(v);
  }
}

}  // namespace

int64_t NpyArray::numel() const {
  int64_t n = 1;
  for (int64_t s : shape) n *= s;
  return n;
}

size_t NpyArray::item_size() const { return DtypeSize(dtype, "npy"); }

std::vector<double> NpyArray::ToDouble() const {
  std::vector<double> out;
  const char kind = dtype.size() > 1 ? dtype[1] : '?';
  const size_t n = item_size();
  if (kind == 'f' && n == 4) Convert<float>(data, &out);
  else if (kind == 'f' && n == 8) Convert<double>(data, &out);
  else if (kind == 'u' && n == 1) Convert<uint8_t>(data, &out);
  else if (kind == 'u' && n == 2) Convert<uint16_t>(data, &out);
  else if (kind == 'u' && n == 4) Convert<uint32_t>(data, &out);
  else if (kind == 'u' && n == 8) Convert<uint64_t>(data, &out);
  else if (kind == 'i' && n == 1) Convert<int8_t>(data, &out);
  else if (kind == 'i' && n == 2) Convert<int16_t>(data, &out);
  else if (kind == 'i' && n == 4) Convert<int32_t>(data, &out);
  else if (kind == 'i' && n == 8) Convert<int64_t>(data, &out);
  else throw std::runtime_error("npy: unsupported dtype '" + dtype + "'");
  return out;
}

NpyArray ReadNpy(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot open .npy file");
  char magic[6];
  if (!in.read(magic, 6) || std::memcmp(magic, kMagic, 6) != 0)
    throw std::runtime_error(path + ": not a .npy file (bad magic)");
  unsigned char version[2];
  if (!in.read(reinterpret_cast<char*>(version), 2)) throw std::runtime_error(path + ": truncated .npy header");
  uint32_t header_len = 0;
  if (version[0] == 1) {
    unsigned char b[2];
    if (!in.read(reinterpret_cast<char*>(b), 2)) throw std::runtime_error(path + ": truncated .npy header");
    header_len = b[0] | (b[1] << 8);
  } else if (version[0] == 2 || version[0] == 3) {
    unsigned char b[4];
    if (!in.read(reinterpret_cast<char*>(b), 4)) throw std::runtime_error(path + ": truncated .npy header");
    header_len = b[0] | (b[1] << 8) | (b[2] << 16) | (static_cast<uint32_t>(b[3]) << 24);
  } else {
    throw std::runtime_error(path + ": unsupported .npy version " + std::to_string(version[0]));
  }
  if (header_len > (1u << 20)) throw std::runtime_error(path + ": .npy header too long");
  std::string header(header_len, '\0');
  if (!in.read(header.data(), header_len)) throw std::runtime_error(path + ": truncated .npy header");

  NpyArray a;
  std::smatch m;
  if (!std::regex_search(header, m, std::regex("'descr'\\s*:\\s*'([^']*)'")))
    throw std::runtime_error(path + ": .npy header has no descr");
  a.dtype = m[1];
  if (!std::regex_search(header, m, std::regex("'fortran_order'\\s*:\\s*(True|False)")))
    throw std::runtime_error(path + ": .npy header has no fortran_order");
  if (m[1] == "True") throw std::runtime_error(path + ": Fortran-order .npy arrays are not supported");
  if (!std::regex_search(header, m, std::regex("'shape'\\s*:\\s*\\(([^)]*)\\)")))
    throw std::runtime_error(path + ": .npy header has no shape");
  {
    std::string dims = m[1];
    for (char& c : dims)
      if (c == ',') c = ' ';
    std::istringstream ds(dims);
    long long d;
    while (ds >> d) {
      if (d < 0) throw std::runtime_error(path + ": negative .npy dimension");
      a.shape.push_back(d);
    }
  }
  const size_t bytes = static_cast<size_t>(a.numel()) * DtypeSize(a.dtype, path);
  a.data.resize(bytes);
  if (bytes && !in.read(a.data.data(), static_cast<std::streamsize>(bytes)))
    throw std::runtime_error(path + ": .npy data truncated (expected " + std::to_string(bytes) + " bytes)");
  return a;
}

void WriteNpy(const std::string& path, const NpyArray& array, files::Durability durability) {
  const size_t expected = static_cast<size_t>(array.numel()) * DtypeSize(array.dtype, path);
  if (array.data.size() != expected)
    throw std::invalid_argument(path + ": npy data has " + std::to_string(array.data.size()) + " bytes, shape needs " +
                                std::to_string(expected));
  std::string shape = "(";
  for (size_t i = 0; i < array.shape.size(); ++i) shape += std::to_string(array.shape[i]) + (i + 1 < array.shape.size() || array.shape.size() == 1 ? ", " : "");
  if (array.shape.size() == 1) shape.erase(shape.size() - 1);  // "(5, " -> "(5,"
  shape += ")";
  std::string header = "{'descr': '" + array.dtype + "', 'fortran_order': False, 'shape': " + shape + ", }";
  const size_t unpadded = 10 + header.size() + 1;
  header.append((64 - unpadded % 64) % 64, ' ');
  header.push_back('\n');
  if (header.size() > 65535) throw std::invalid_argument(path + ": npy header too long");

  files::AtomicFile out(path, durability);
  out.Write(kMagic, 6);
  const char version[2] = {1, 0};
  out.Write(version, 2);
  const unsigned char len[2] = {static_cast<unsigned char>(header.size() & 0xff),
                                static_cast<unsigned char>(header.size() >> 8)};
  out.Write(len, 2);
  out.Write(header.data(), header.size());
  out.Write(array.data.data(), array.data.size());
  out.Commit();
}

cv::Mat ReadNpyImage(const std::string& path) {
  const NpyArray a = ReadNpy(path);
  int64_t h = 0, w = 0;
  if (a.shape.size() == 2) {
    h = a.shape[0];
    w = a.shape[1];
  } else if (a.shape.size() == 3 && a.shape[0] == 1) {
    h = a.shape[1];
    w = a.shape[2];
  } else if (a.shape.size() == 3 && a.shape[2] == 1) {
    h = a.shape[0];
    w = a.shape[1];
  } else {
    std::string s;
    for (int64_t d : a.shape) s += std::to_string(d) + " ";
    throw std::runtime_error(path + ": expected a 2-D depth array [H, W], got shape [ " + s + "]");
  }
  if (h == 0 || w == 0) throw std::runtime_error(path + ": empty depth array");
  const std::vector<double> v = a.ToDouble();
  cv::Mat out(static_cast<int>(h), static_cast<int>(w), CV_32F);
  for (int64_t i = 0; i < h * w; ++i) out.ptr<float>()[i] = static_cast<float>(v[i]);
  return out;
}

void WriteNpyImage(const std::string& path, const cv::Mat& image, files::Durability durability) {
  if (image.type() != CV_32FC1 || image.empty())
    throw std::invalid_argument(path + ": WriteNpyImage needs a non-empty CV_32FC1 image");
  NpyArray a;
  a.dtype = "<f4";
  a.shape = {image.rows, image.cols};
  a.data.resize(static_cast<size_t>(image.rows) * image.cols * sizeof(float));
  for (int r = 0; r < image.rows; ++r)
    std::memcpy(a.data.data() + static_cast<size_t>(r) * image.cols * sizeof(float), image.ptr<float>(r),
                image.cols * sizeof(float));
  WriteNpy(path, a, durability);
}

}  // namespace rdvo::eval
