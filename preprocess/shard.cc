// HDF5 shard writer and reader (C API behind small RAII handles). Layout: docs/shard_format.md.
#include "preprocess/shard.h"

#include "common/atomic_file.h"
#include "preprocess/hdf5_access.h"
#include <hdf5.h>
#include <opencv2/imgproc.hpp>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <sstream>
#include <stdexcept>

namespace rdvo::preprocess {
namespace {

namespace fs = std::filesystem;

// Owns an HDF5 identifier of any kind.
class Hid {
 public:
  Hid() = default;
  explicit Hid(hid_t id) : id_(id) {}
  ~Hid() { Reset(); }
  Hid(Hid&& o) noexcept : id_(o.id_) { o.id_ = -1; }
  Hid& operator=(Hid&& o) noexcept {
    if (this != &o) {
      Reset();
      id_ = o.id_;
      o.id_ = -1;
    }
    return *this;
  }
  Hid(const Hid&) = delete;
  Hid& operator=(const Hid&) = delete;
  void Reset() {
    if (id_ >= 0) H5Idec_ref(id_);
    id_ = -1;
  }
  hid_t get() const { return id_; }
  bool valid() const { return id_ >= 0; }
  hid_t release() {
    const hid_t id = id_;
    id_ = -1;
    return id;
  }

 private:
  hid_t id_ = -1;
};

void SilenceHdf5() {
  static const bool done = [] {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    return true;
  }();
  (void)done;
}

Hid Check(hid_t id, const std::string& file, const std::string& what) {
  if (id < 0) throw std::runtime_error(file + ": HDF5 error: " + what + Hdf5OsCause());
  return Hid(id);
}
void CheckStatus(herr_t status, const std::string& file, const std::string& what) {
  if (status < 0) throw std::runtime_error(file + ": HDF5 error: " + what + Hdf5OsCause());
}

std::string DriveGroupName(size_t i) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "drive_%04zu", i);
  return buf;
}

// ---- attributes -------------------------------------------------------------------------------------

void WriteStringAttr(hid_t obj, const std::string& name, const std::string& value, const std::string& file) {
  Hid type = Check(H5Tcopy(H5T_C_S1), file, "H5Tcopy");
  CheckStatus(H5Tset_size(type.get(), std::max<size_t>(1, value.size())), file, "H5Tset_size");
  CheckStatus(H5Tset_strpad(type.get(), H5T_STR_NULLPAD), file, "H5Tset_strpad");
  Hid space = Check(H5Screate(H5S_SCALAR), file, "H5Screate");
  Hid attr = Check(H5Acreate2(obj, name.c_str(), type.get(), space.get(), H5P_DEFAULT, H5P_DEFAULT), file,
                   "create attribute " + name);
  std::string padded = value.empty() ? std::string(1, '\0') : value;
  CheckStatus(H5Awrite(attr.get(), type.get(), padded.data()), file, "write attribute " + name);
}

template <typename T>
hid_t NativeType();
template <>
hid_t NativeType<int32_t>() { return H5T_NATIVE_INT32; }
template <>
hid_t NativeType<uint32_t>() { return H5T_NATIVE_UINT32; }
template <>
hid_t NativeType<int64_t>() { return H5T_NATIVE_INT64; }
template <>
hid_t NativeType<double>() { return H5T_NATIVE_DOUBLE; }

template <typename T>
hid_t FileType();
template <>
hid_t FileType<int32_t>() { return H5T_STD_I32LE; }
template <>
hid_t FileType<uint32_t>() { return H5T_STD_U32LE; }
template <>
hid_t FileType<int64_t>() { return H5T_STD_I64LE; }
template <>
hid_t FileType<double>() { return H5T_IEEE_F64LE; }

template <typename T>
void WriteScalarAttr(hid_t obj, const std::string& name, T value, const std::string& file) {
  Hid space = Check(H5Screate(H5S_SCALAR), file, "H5Screate");
  Hid attr = Check(H5Acreate2(obj, name.c_str(), FileType<T>(), space.get(), H5P_DEFAULT, H5P_DEFAULT), file,
                   "create attribute " + name);
  CheckStatus(H5Awrite(attr.get(), NativeType<T>(), &value), file, "write attribute " + name);
}

std::string ReadStringAttr(hid_t obj, const std::string& name, const std::string& file, const std::string& where) {
  if (H5Aexists(obj, name.c_str()) <= 0)
    throw std::runtime_error(file + ": " + where + " lacks attribute '" + name + "' (not an rdvo shard?)");
  Hid attr = Check(H5Aopen(obj, name.c_str(), H5P_DEFAULT), file, "open attribute " + where + "/" + name);
  Hid type = Check(H5Aget_type(attr.get()), file, "attribute type " + name);
  if (H5Tget_class(type.get()) != H5T_STRING || H5Tis_variable_str(type.get()) > 0)
    throw std::runtime_error(file + ": attribute " + where + "/" + name + " is not a fixed-length string");
  const size_t size = H5Tget_size(type.get());
  std::string value(size, '\0');
  Hid mem = Check(H5Tcopy(H5T_C_S1), file, "H5Tcopy");
  CheckStatus(H5Tset_size(mem.get(), size), file, "H5Tset_size");
  CheckStatus(H5Tset_strpad(mem.get(), H5T_STR_NULLPAD), file, "H5Tset_strpad");
  CheckStatus(H5Aread(attr.get(), mem.get(), value.data()), file, "read attribute " + where + "/" + name);
  while (!value.empty() && value.back() == '\0') value.pop_back();
  return value;
}

template <typename T>
T ReadScalarAttr(hid_t obj, const std::string& name, const std::string& file, const std::string& where) {
  if (H5Aexists(obj, name.c_str()) <= 0)
    throw std::runtime_error(file + ": " + where + " lacks attribute '" + name + "' (not an rdvo shard?)");
  Hid attr = Check(H5Aopen(obj, name.c_str(), H5P_DEFAULT), file, "open attribute " + where + "/" + name);
  T value{};
  CheckStatus(H5Aread(attr.get(), NativeType<T>(), &value), file, "read attribute " + where + "/" + name);
  return value;
}

// ---- datasets ---------------------------------------------------------------------------------------

struct DatasetSpec {
  std::vector<hsize_t> dims;
  std::vector<hsize_t> chunk;
  ChunkFilters filters{0, false};
};

Hid CreateDataset(hid_t group, const std::string& name, hid_t file_type, const DatasetSpec& spec,
                  const std::string& file) {
  std::vector<hsize_t> maxdims = spec.dims;
  maxdims[0] = H5S_UNLIMITED;  // allows empty (0-row) chunked datasets
  Hid space = Check(H5Screate_simple(static_cast<int>(spec.dims.size()), spec.dims.data(), maxdims.data()), file,
                    "dataspace of " + name);
  Hid dcpl = Check(H5Pcreate(H5P_DATASET_CREATE), file, "H5Pcreate");
  CheckStatus(H5Pset_obj_track_times(dcpl.get(), 0), file, "track times");  // byte-reproducible files
  std::vector<hsize_t> chunk = spec.chunk;
  for (auto& c : chunk) c = std::max<hsize_t>(1, c);
  CheckStatus(H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data()), file, "chunk " + name);
  try {
    SetChunkFilters(dcpl.get(), spec.filters);
  } catch (const std::exception& e) {
    throw std::runtime_error(file + ": " + name + ": " + e.what());
  }
  return Check(H5Dcreate2(group, name.c_str(), file_type, space.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT), file,
               "create dataset " + name);
}

template <typename T>
uint32_t WriteWhole(hid_t group, const std::string& name, const std::vector<T>& data, std::vector<hsize_t> dims,
                    const std::string& file) {
  DatasetSpec spec;
  spec.dims = dims;
  spec.chunk = dims;
  Hid ds = CreateDataset(group, name, FileType<T>(), spec, file);
  if (!data.empty())
    CheckStatus(H5Dwrite(ds.get(), NativeType<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()), file,
                "write dataset " + name);
  const uint32_t crc = Crc32(data.data(), data.size() * sizeof(T));
  WriteScalarAttr<uint32_t>(ds.get(), "crc32", crc, file);
  return crc;
}

// Stores an encoded chunk (chunk_codec.h) as row `row` of a dataset chunked one row per chunk.
void WriteChunkRow(hid_t ds, hsize_t row, size_t rank, const std::vector<uint8_t>& chunk, const std::string& file,
                   const std::string& what) {
  std::vector<hsize_t> offset(rank, 0);
  offset[0] = row;
  CheckStatus(H5Dwrite_chunk(ds, H5P_DEFAULT, /*filters=*/0, offset.data(), chunk.size(), chunk.data()), file,
              "write " + what);
}

void ReadRow(hid_t ds, hsize_t row, const std::vector<hsize_t>& dims, hid_t mem_type, void* data,
             const std::string& file, const std::string& what) {
  Hid fspace = Check(H5Dget_space(ds), file, "space of " + what);
  std::vector<hsize_t> start(dims.size(), 0), count = dims;
  start[0] = row;
  count[0] = 1;
  CheckStatus(H5Sselect_hyperslab(fspace.get(), H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr), file,
              "select " + what);
  Hid mspace = Check(H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr), file, "mem space");
  if (H5Dread(ds, mem_type, mspace.get(), fspace.get(), H5P_DEFAULT, data) < 0)
    throw std::runtime_error(file + ": cannot read " + what +
                             " (Fletcher32 checksum mismatch, corrupt compressed data or I/O error)");
}

std::vector<hsize_t> DatasetDims(hid_t ds, const std::string& file, const std::string& what) {
  Hid space = Check(H5Dget_space(ds), file, "space of " + what);
  const int rank = H5Sget_simple_extent_ndims(space.get());
  if (rank < 0) throw std::runtime_error(file + ": bad dataspace of " + what);
  std::vector<hsize_t> dims(rank);
  H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr);
  return dims;
}

Hid OpenDataset(hid_t group, const std::string& name, const std::string& file, const std::string& where) {
  if (H5Lexists(group, name.c_str(), H5P_DEFAULT) <= 0)
    throw std::runtime_error(file + ": missing dataset " + where + "/" + name);
  return Check(H5Dopen2(group, name.c_str(), H5P_DEFAULT), file, "open dataset " + where + "/" + name);
}

// Reads a whole dataset, checks its shape [dims...] (dims[i] < 0 = any) and its crc32 attribute.
template <typename T>
std::vector<T> ReadWhole(hid_t group, const std::string& name, const std::vector<int64_t>& expect_dims,
                         bool verify, const std::string& file, const std::string& where, uint32_t* crc_out) {
  const std::string what = where + "/" + name;
  Hid ds = OpenDataset(group, name, file, where);
  const auto dims = DatasetDims(ds.get(), file, what);
  if (dims.size() != expect_dims.size())
    throw std::runtime_error(file + ": dataset " + what + " has rank " + std::to_string(dims.size()) + ", expected " +
                             std::to_string(expect_dims.size()));
  size_t n = 1;
  for (size_t i = 0; i < dims.size(); ++i) {
    if (expect_dims[i] >= 0 && static_cast<int64_t>(dims[i]) != expect_dims[i])
      throw std::runtime_error(file + ": dataset " + what + " has dim " + std::to_string(i) + " = " +
                               std::to_string(dims[i]) + ", expected " + std::to_string(expect_dims[i]));
    // Metadata datasets are small (frames/depth are read row by row elsewhere): over 1 GiB means
    // corruption; checked before multiplying so that n * sizeof(T) cannot overflow.
    constexpr size_t kMaxElements = (size_t{1} << 30) / sizeof(T);
    if (dims[i] != 0 && n > kMaxElements / dims[i])
      throw std::runtime_error(file + ": dataset " + what + " claims more than 1 GiB (corrupt shard)");
    n *= dims[i];
  }
  std::vector<T> data(n);
  if (n > 0 && H5Dread(ds.get(), NativeType<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data()) < 0)
    throw std::runtime_error(file + ": cannot read dataset " + what +
                             " (Fletcher32 checksum mismatch, corrupt data or I/O error)");
  const uint32_t stored = ReadScalarAttr<uint32_t>(ds.get(), "crc32", file, what);
  if (verify) {
    const uint32_t crc = Crc32(data.data(), data.size() * sizeof(T));
    if (crc != stored) {
      char buf[96];
      std::snprintf(buf, sizeof(buf), " (stored %08x, computed %08x)", stored, crc);
      throw std::runtime_error(file + ": checksum mismatch in dataset " + what + buf);
    }
  }
  if (crc_out) *crc_out = stored;
  return data;
}

std::string TempNameFor(const std::string& path) {
  static std::atomic<int> counter{0};
  return path + ".tmp." + std::to_string(getpid()) + "." + std::to_string(counter++);
}

std::string HexCrc(uint32_t crc) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "crc32:%08x", crc);
  return buf;
}

}  // namespace

std::mutex& Hdf5Mutex() {
  static std::mutex m;
  return m;
}

uint32_t Crc32(const void* data, size_t size, uint32_t crc) {
  const auto* p = static_cast<const Bytef*>(data);
  // zlib takes uInt lengths: feed huge ranges in pieces.
  while (size > 0) {
    const uInt n = static_cast<uInt>(std::min<size_t>(size, 1u << 30));
    crc = static_cast<uint32_t>(crc32(crc, p, n));
    p += n;
    size -= n;
  }
  return crc;
}

uint32_t Crc32Combine(uint32_t crc_a, uint32_t crc_b, size_t size_b) {
  return static_cast<uint32_t>(crc32_combine(crc_a, crc_b, static_cast<z_off_t>(size_b)));
}

void DriveMeta::Check() const {
  const auto F = static_cast<size_t>(num_frames());
  auto fail = [&](const std::string& what) {
    throw std::invalid_argument("drive '" + name + "': " + what);
  };
  if (name.empty()) fail("empty name");
  if (height <= 0 || width <= 0) fail("bad resolution");
  if (channels != 1 && channels != 3) fail("channels must be 1 or 3");
  if (T_world_cam.size() != F || source_files.size() != F || timestamps.size() != F)
    fail("per-frame arrays differ in length");
  if (seq_len < 1) fail("seq_len must be >= 1");
  for (const auto& w : windows) {
    if (static_cast<int>(w.size()) != seq_len) fail("window length differs from seq_len");
    for (size_t j = 0; j < w.size(); ++j) {
      if (w[j] < 0 || static_cast<size_t>(w[j]) >= F) fail("window frame index out of range");
      if (j > 0 && w[j] <= w[j - 1]) fail("window frame indices not increasing");
    }
  }
}

void ShardWriterOptions::Check() const {
  filters().Check();
}

// ================================ writer ===============================================================

struct ShardWriter::Impl {
  std::string path, temp_path;
  ShardWriterOptions options;
  Hid file;
  ShardSummary summary;
  uint32_t content_crc = 0;
  bool finished = false;
};

ShardWriter::ShardWriter(const std::string& path, ShardWriterOptions options) : impl_(new Impl) {
  options.Check();
  SilenceHdf5();
  impl_->path = path;
  impl_->temp_path = TempNameFor(path);
  impl_->options = std::move(options);
  std::lock_guard<std::mutex> lock(Hdf5Mutex());
  Hid fcpl = Check(H5Pcreate(H5P_FILE_CREATE), path, "H5Pcreate");
  Hid fapl(Hdf5FileAccess(Hdf5Access::kWrite, path));
  const hid_t file = H5Fcreate(impl_->temp_path.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get());
  if (file < 0) {
    const std::string why = Hdf5OpenFailure("cannot create file");
    // HDF5 creates the file before it locks it: a refused lock leaves it behind, and the destructor that
    // would remove it does not run for a constructor that throws.
    std::error_code ec;
    fs::remove(impl_->temp_path, ec);
    throw std::runtime_error(impl_->temp_path + ": HDF5 error: " + why);
  }
  impl_->file = Hid(file);
  impl_->summary.path = path;
}

ShardWriter::~ShardWriter() {
  if (impl_ && !impl_->finished) {
    std::lock_guard<std::mutex> lock(Hdf5Mutex());
    impl_->file.Reset();
    std::error_code ec;
    fs::remove(impl_->temp_path, ec);
  }
}

EncodedFrame EncodeImage(const cv::Mat& image, int height, int width, const ChunkFilters& filters) {
  if ((image.type() != CV_8UC3 && image.type() != CV_8UC1) || image.rows != height || image.cols != width ||
      !image.isContinuous())
    throw std::invalid_argument("image is not continuous CV_8UC3 or CV_8UC1 " + std::to_string(width) + "x" +
                                std::to_string(height));
  const size_t bytes = static_cast<size_t>(height) * width * image.channels();
  return {EncodeChunk(image.data, bytes, 1, filters), Crc32(image.data, bytes), bytes};
}

EncodedFrame EncodeDepth(const cv::Mat& depth, int height, int width, const ChunkFilters& filters) {
  if (depth.type() != CV_32F || depth.rows != height || depth.cols != width)
    throw std::invalid_argument("depth is not CV_32F of the image size");
  std::vector<uint16_t> q(static_cast<size_t>(height) * width);
  for (int r = 0; r < height; ++r) {
    const float* row = depth.ptr<float>(r);
    for (int c = 0; c < width; ++c) {
      const float z = row[c];
      const double v = (std::isfinite(z) && z > 0) ? std::round(z * kDepthScale) : 0.0;
      q[static_cast<size_t>(r) * width + c] = static_cast<uint16_t>(std::clamp(v, 0.0, 65535.0));
    }
  }
  const size_t bytes = q.size() * sizeof(uint16_t);
  return {EncodeChunk(q.data(), bytes, sizeof(uint16_t), filters), Crc32(q.data(), bytes), bytes};
}

EncodedDrive EncodeDrive(const DriveMeta& meta, const std::vector<cv::Mat>& images, const std::vector<cv::Mat>& depths,
                         const ChunkFilters& filters) {
  meta.Check();
  const size_t F = static_cast<size_t>(meta.num_frames());
  if (images.size() != F) throw std::invalid_argument("drive " + meta.name + ": image count mismatch");
  if (meta.has_depth && depths.size() != F) throw std::invalid_argument("drive " + meta.name + ": depth count mismatch");
  EncodedDrive out;
  out.meta = meta;
  out.filters = filters;
  try {
    for (const auto& im : images) {
      if (im.channels() != meta.channels)
        throw std::invalid_argument("an image has " + std::to_string(im.channels()) + " channels, the drive " +
                                    std::to_string(meta.channels));
      out.frames.push_back(EncodeImage(im, meta.height, meta.width, filters));
    }
    if (meta.has_depth)
      for (const auto& d : depths) out.depths.push_back(EncodeDepth(d, meta.height, meta.width, filters));
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument("drive " + meta.name + ": " + e.what());
  }
  return out;
}

void ShardWriter::AddDrive(const DriveMeta& meta, const std::vector<cv::Mat>& images,
                           const std::vector<cv::Mat>& depths) {
  try {
    AddEncodedDrive(EncodeDrive(meta, images, depths, impl_->options.filters()));
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(impl_->path + ": " + e.what());
  }
}

void ShardWriter::AddEncodedDrive(const EncodedDrive& drive) {
  if (impl_->finished) throw std::logic_error("ShardWriter::AddEncodedDrive after Finish");
  const DriveMeta& meta = drive.meta;
  meta.Check();
  const std::string& file = impl_->path;
  const size_t F = static_cast<size_t>(meta.num_frames());
  const int H = meta.height, W = meta.width, C = meta.channels;
  if (drive.filters != impl_->options.filters())
    throw std::invalid_argument(file + ": drive " + meta.name + " was encoded with other compression options");
  if (drive.frames.size() != F) throw std::invalid_argument(file + ": drive " + meta.name + ": image count mismatch");
  if (drive.depths.size() != (meta.has_depth ? F : 0))
    throw std::invalid_argument(file + ": drive " + meta.name + ": depth count mismatch");
  const size_t image_bytes = static_cast<size_t>(H) * W * C, depth_bytes = static_cast<size_t>(H) * W * 2;
  for (const auto& e : drive.frames)
    if (e.raw_bytes != image_bytes)
      throw std::invalid_argument(file + ": drive " + meta.name + ": an encoded image of " +
                                  std::to_string(e.raw_bytes) + " bytes, the drive's are " + std::to_string(image_bytes));
  for (const auto& e : drive.depths)
    if (e.raw_bytes != depth_bytes)
      throw std::invalid_argument(file + ": drive " + meta.name + ": an encoded depth map of the wrong size");
  std::vector<double> K(9), T(F * 16), ts(meta.timestamps);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K[r * 3 + c] = meta.K(r, c);
  for (size_t f = 0; f < F; ++f)
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) T[f * 16 + r * 4 + c] = meta.T_world_cam[f](r, c);
  size_t name_len = 1;
  for (const auto& s : meta.source_files) name_len = std::max(name_len, s.size());
  std::vector<char> names(F * name_len, '\0');
  for (size_t f = 0; f < F; ++f) std::memcpy(&names[f * name_len], meta.source_files[f].data(), meta.source_files[f].size());
  const size_t N = static_cast<size_t>(meta.seq_len), Wn = meta.windows.size();
  std::vector<int32_t> windows(Wn * N);
  for (size_t w = 0; w < Wn; ++w)
    for (size_t j = 0; j < N; ++j) windows[w * N + j] = meta.windows[w][j];
  // The dataset CRC is the CRC of all frames in order, combined from the per-frame ones.
  auto per_frame = [](const std::vector<EncodedFrame>& frames, size_t frame_bytes, uint32_t* whole) {
    std::vector<uint32_t> crcs;
    *whole = 0;
    for (const auto& e : frames) {
      crcs.push_back(e.crc32);
      *whole = Crc32Combine(*whole, e.crc32, frame_bytes);
    }
    return crcs;
  };

  std::lock_guard<std::mutex> lock(Hdf5Mutex());
  const size_t index = impl_->summary.drives.size();
  const std::string gname = DriveGroupName(index);
  Hid gcpl = Check(H5Pcreate(H5P_GROUP_CREATE), file, "H5Pcreate");
  CheckStatus(H5Pset_obj_track_times(gcpl.get(), 0), file, "track times");
  Hid group = Check(H5Gcreate2(impl_->file.get(), gname.c_str(), H5P_DEFAULT, gcpl.get(), H5P_DEFAULT), file,
                    "create group " + gname);
  hid_t g = group.get();
  WriteStringAttr(g, "name", meta.name, file);
  WriteScalarAttr<int32_t>(g, "height", H, file);
  WriteScalarAttr<int32_t>(g, "width", W, file);
  WriteScalarAttr<int32_t>(g, "seq_len", meta.seq_len, file);
  WriteScalarAttr<int32_t>(g, "has_depth", meta.has_depth ? 1 : 0, file);
  WriteScalarAttr<int32_t>(g, "has_poses", meta.has_poses ? 1 : 0, file);

  std::vector<uint32_t> crcs;
  // frames
  {
    DatasetSpec spec;
    spec.dims = {F, static_cast<hsize_t>(H), static_cast<hsize_t>(W), static_cast<hsize_t>(C)};
    spec.chunk = {1, static_cast<hsize_t>(H), static_cast<hsize_t>(W), static_cast<hsize_t>(C)};
    spec.filters = impl_->options.filters();
    Hid ds = CreateDataset(g, "frames", H5T_STD_U8LE, spec, file);
    for (size_t f = 0; f < F; ++f)
      WriteChunkRow(ds.get(), f, spec.dims.size(), drive.frames[f].chunk, file, gname + "/frames");
    uint32_t crc = 0;
    const std::vector<uint32_t> frame_crc = per_frame(drive.frames, image_bytes, &crc);
    WriteScalarAttr<uint32_t>(ds.get(), "crc32", crc, file);
    WriteScalarAttr<int32_t>(ds.get(), "compression_level", impl_->options.compression_level, file);
    crcs.push_back(crc);
    crcs.push_back(WriteWhole<uint32_t>(g, "frames_crc32", frame_crc, {F}, file));
  }
  if (meta.has_depth) {
    DatasetSpec spec;
    spec.dims = {F, static_cast<hsize_t>(H), static_cast<hsize_t>(W)};
    spec.chunk = {1, static_cast<hsize_t>(H), static_cast<hsize_t>(W)};
    spec.filters = impl_->options.filters();
    Hid ds = CreateDataset(g, "depth", H5T_STD_U16LE, spec, file);
    for (size_t f = 0; f < F; ++f)
      WriteChunkRow(ds.get(), f, spec.dims.size(), drive.depths[f].chunk, file, gname + "/depth");
    uint32_t crc = 0;
    const std::vector<uint32_t> frame_crc = per_frame(drive.depths, depth_bytes, &crc);
    WriteScalarAttr<uint32_t>(ds.get(), "crc32", crc, file);
    WriteScalarAttr<double>(ds.get(), "scale", kDepthScale, file);
    crcs.push_back(crc);
    crcs.push_back(WriteWhole<uint32_t>(g, "depth_crc32", frame_crc, {F}, file));
  }
  crcs.push_back(WriteWhole<double>(g, "K", K, {3, 3}, file));
  crcs.push_back(WriteWhole<double>(g, "T_world_cam", T, {F, 4, 4}, file));
  crcs.push_back(WriteWhole<int64_t>(g, "source_index", meta.source_index, {F}, file));
  crcs.push_back(WriteWhole<double>(g, "timestamps", ts, {F}, file));
  crcs.push_back(WriteWhole<int32_t>(g, "windows", windows, {Wn, N}, file));
  {
    Hid type = Check(H5Tcopy(H5T_C_S1), file, "H5Tcopy");
    CheckStatus(H5Tset_size(type.get(), name_len), file, "H5Tset_size");
    CheckStatus(H5Tset_strpad(type.get(), H5T_STR_NULLPAD), file, "H5Tset_strpad");
    DatasetSpec spec;
    spec.dims = {F};
    spec.chunk = {F};
    Hid ds = CreateDataset(g, "source_files", type.get(), spec, file);
    CheckStatus(H5Dwrite(ds.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, names.data()), file,
                "write source_files");
    const uint32_t crc = Crc32(names.data(), names.size());
    WriteScalarAttr<uint32_t>(ds.get(), "crc32", crc, file);
    crcs.push_back(crc);
  }
  impl_->content_crc = Crc32(crcs.data(), crcs.size() * sizeof(uint32_t), impl_->content_crc);
  impl_->summary.drives.push_back(meta.name);
  impl_->summary.drive_frames.push_back(static_cast<int64_t>(F));
  impl_->summary.drive_windows.push_back(static_cast<int64_t>(Wn));
  impl_->summary.frames += static_cast<int64_t>(F);
  impl_->summary.windows += static_cast<int64_t>(Wn);
}

void ShardWriter::AddSkippedDrive(const std::string& name) {
  if (impl_->finished) throw std::logic_error("ShardWriter::AddSkippedDrive after Finish");
  impl_->summary.skipped_drives.push_back(name);
}

ShardSummary ShardWriter::Finish() {
  if (impl_->finished) throw std::logic_error("ShardWriter::Finish called twice");
  {
    std::lock_guard<std::mutex> lock(Hdf5Mutex());
    const std::string& file = impl_->path;
    hid_t root = impl_->file.get();
    WriteScalarAttr<int32_t>(root, "format_version", kShardFormatVersion, file);
    // Optional (absent when nothing was skipped, so such shards are unchanged byte for byte).
    if (!impl_->summary.skipped_drives.empty())
      WriteStringAttr(root, "skipped_drives", nlohmann::json(impl_->summary.skipped_drives).dump(), file);
    WriteStringAttr(root, "rdvo_version", RDVO_VERSION, file);
    WriteStringAttr(root, "config", impl_->options.config.dump(), file);
    WriteScalarAttr<int32_t>(root, "num_drives", static_cast<int32_t>(impl_->summary.drives.size()), file);
    WriteScalarAttr<uint32_t>(root, "content_crc32", impl_->content_crc, file);
    CheckStatus(H5Fflush(root, H5F_SCOPE_GLOBAL), file, "flush");
    // Close explicitly and check: a failed close (disk full while writing the last metadata) must not
    // be renamed into place.
    const hid_t id = impl_->file.release();
    CheckStatus(H5Fclose(id), file, "close");
  }
  files::CommitFile(impl_->temp_path, impl_->path);  // fsync, rename, fsync the folder
  impl_->finished = true;
  impl_->summary.checksum = HexCrc(impl_->content_crc);
  impl_->summary.bytes = static_cast<int64_t>(fs::file_size(impl_->path));
  return impl_->summary;
}

// ================================ reader ===============================================================

struct ShardReader::Impl {
  std::string path;
  bool verify = true;
  Hid file;
  std::vector<DriveMeta> drives;
  std::vector<std::vector<uint32_t>> frame_crc, depth_crc;
  nlohmann::json config;
  std::string version;
  std::vector<std::string> skipped_drives;
  int format_version = 0;
  int compression_level = 0;
  uint32_t content_crc = 0;
};

ShardReader::ShardReader(const std::string& path, bool verify_checksums) : impl_(new Impl) {
  SilenceHdf5();
  impl_->path = path;
  impl_->verify = verify_checksums;
  if (!fs::is_regular_file(path)) throw std::runtime_error(path + ": shard file does not exist");
  std::lock_guard<std::mutex> lock(Hdf5Mutex());
  if (H5Fis_hdf5(path.c_str()) <= 0)
    throw std::runtime_error(path + ": not an HDF5 file (no HDF5 signature: truncated, or not a shard)");
  // Read-only, without a file lock (hdf5_access.h): shards are read on file systems that have none.
  // HDF5 refuses a file shorter than its stored end-of-file address, so a truncated shard stops here.
  Hid fapl(Hdf5FileAccess(Hdf5Access::kRead, path));
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl.get());
  if (file < 0)
    throw std::runtime_error(path + ": HDF5 error: " +
                             Hdf5OpenFailure("cannot open file", " (truncated or corrupt shard; re-run rdvo preprocess)"));
  impl_->file = Hid(file);
  hid_t root = impl_->file.get();
  impl_->format_version = ReadScalarAttr<int32_t>(root, "format_version", path, "/");
  if (impl_->format_version < kOldestReadableShardFormatVersion || impl_->format_version > kShardFormatVersion)
    throw std::runtime_error(path + ": shard format version " + std::to_string(impl_->format_version) +
                             ", this rdvo reads versions " + std::to_string(kOldestReadableShardFormatVersion) +
                             " to " + std::to_string(kShardFormatVersion) + " (re-run rdvo preprocess)");
  impl_->version = ReadStringAttr(root, "rdvo_version", path, "/");
  const std::string config = ReadStringAttr(root, "config", path, "/");
  try {
    impl_->config = nlohmann::json::parse(config);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": attribute /config is not valid JSON: " + e.what());
  }
  if (H5Aexists(root, "skipped_drives") > 0) {
    const std::string skipped = ReadStringAttr(root, "skipped_drives", path, "/");
    try {
      impl_->skipped_drives = nlohmann::json::parse(skipped).get<std::vector<std::string>>();
    } catch (const std::exception& e) {
      throw std::runtime_error(path + ": attribute /skipped_drives is not a JSON list of names: " + e.what());
    }
  }
  impl_->content_crc = ReadScalarAttr<uint32_t>(root, "content_crc32", path, "/");
  const int num_drives = ReadScalarAttr<int32_t>(root, "num_drives", path, "/");
  uint32_t content_crc = 0;
  for (int i = 0; i < num_drives; ++i) {
    const std::string gname = DriveGroupName(i);
    const std::string where = "/" + gname;
    if (H5Lexists(root, gname.c_str(), H5P_DEFAULT) <= 0)
      throw std::runtime_error(path + ": missing group " + where);
    Hid group = Check(H5Gopen2(root, gname.c_str(), H5P_DEFAULT), path, "open group " + where);
    hid_t g = group.get();
    DriveMeta m;
    m.name = ReadStringAttr(g, "name", path, where);
    m.height = ReadScalarAttr<int32_t>(g, "height", path, where);
    m.width = ReadScalarAttr<int32_t>(g, "width", path, where);
    m.seq_len = ReadScalarAttr<int32_t>(g, "seq_len", path, where);
    m.has_depth = ReadScalarAttr<int32_t>(g, "has_depth", path, where) != 0;
    m.has_poses = ReadScalarAttr<int32_t>(g, "has_poses", path, where) != 0;
    // Sizes are used for allocations and index arithmetic below: refuse nonsense before using them.
    auto in_range = [&](const char* attr, int v, int lo, int hi) {
      if (v < lo || v > hi)
        throw std::runtime_error(path + ": attribute " + where + "/" + attr + " = " + std::to_string(v) +
                                 " is out of range [" + std::to_string(lo) + ", " + std::to_string(hi) +
                                 "] (corrupt shard)");
    };
    in_range("height", m.height, 1, kMaxShardImageSide);
    in_range("width", m.width, 1, kMaxShardImageSide);
    in_range("seq_len", m.seq_len, 1, kMaxShardSeqLen);
    std::vector<uint32_t> crcs;
    uint32_t crc = 0;
    {
      Hid ds = OpenDataset(g, "frames", path, where);
      const auto dims = DatasetDims(ds.get(), path, where + "/frames");
      // Version 1 stored every drive as RGB; from version 2 a gray drive has one channel.
      if (dims.size() != 4 || dims[1] != static_cast<hsize_t>(m.height) || dims[2] != static_cast<hsize_t>(m.width) ||
          (dims[3] != 3 && (dims[3] != 1 || impl_->format_version < 2)))
        throw std::runtime_error(path + ": dataset " + where + "/frames has an unexpected shape");
      m.channels = static_cast<int>(dims[3]);
      crcs.push_back(ReadScalarAttr<uint32_t>(ds.get(), "crc32", path, where + "/frames"));
      impl_->compression_level = ReadScalarAttr<int32_t>(ds.get(), "compression_level", path, where + "/frames");
    }
    const int64_t F = [&] {
      Hid ds = OpenDataset(g, "frames", path, where);
      return static_cast<int64_t>(DatasetDims(ds.get(), path, where + "/frames")[0]);
    }();
    if (F > kMaxShardDriveFrames)
      throw std::runtime_error(path + ": dataset " + where + "/frames claims " + std::to_string(F) +
                               " frames, more than " + std::to_string(kMaxShardDriveFrames) + " (corrupt shard)");
    auto frame_crc = ReadWhole<uint32_t>(g, "frames_crc32", {F}, verify_checksums, path, where, &crc);
    crcs.push_back(crc);
    std::vector<uint32_t> depth_crc;
    if (m.has_depth) {
      Hid ds = OpenDataset(g, "depth", path, where);
      const auto dims = DatasetDims(ds.get(), path, where + "/depth");
      if (dims.size() != 3 || static_cast<int64_t>(dims[0]) != F || dims[1] != static_cast<hsize_t>(m.height) ||
          dims[2] != static_cast<hsize_t>(m.width))
        throw std::runtime_error(path + ": dataset " + where + "/depth has an unexpected shape");
      crcs.push_back(ReadScalarAttr<uint32_t>(ds.get(), "crc32", path, where + "/depth"));
      depth_crc = ReadWhole<uint32_t>(g, "depth_crc32", {F}, verify_checksums, path, where, &crc);
      crcs.push_back(crc);
    }
    const auto K = ReadWhole<double>(g, "K", {3, 3}, verify_checksums, path, where, &crc);
    crcs.push_back(crc);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) m.K(r, c) = K[r * 3 + c];
    const auto T = ReadWhole<double>(g, "T_world_cam", {F, 4, 4}, verify_checksums, path, where, &crc);
    crcs.push_back(crc);
    m.T_world_cam.resize(F);
    for (int64_t f = 0; f < F; ++f)
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) m.T_world_cam[f](r, c) = T[f * 16 + r * 4 + c];
    m.source_index = ReadWhole<int64_t>(g, "source_index", {F}, verify_checksums, path, where, &crc);
    crcs.push_back(crc);
    m.timestamps = ReadWhole<double>(g, "timestamps", {F}, verify_checksums, path, where, &crc);
    crcs.push_back(crc);
    const auto win = ReadWhole<int32_t>(g, "windows", {-1, m.seq_len}, verify_checksums, path, where, &crc);
    crcs.push_back(crc);
    for (size_t w = 0; w * m.seq_len < win.size(); ++w)
      m.windows.emplace_back(win.begin() + w * m.seq_len, win.begin() + (w + 1) * m.seq_len);
    {
      const std::string what = where + "/source_files";
      Hid ds = OpenDataset(g, "source_files", path, where);
      Hid type = Check(H5Dget_type(ds.get()), path, "type of " + what);
      const size_t len = H5Tget_size(type.get());
      if (H5Tget_class(type.get()) != H5T_STRING || H5Tis_variable_str(type.get()) > 0 || len == 0 ||
          len > kMaxShardPathLength)
        throw std::runtime_error(path + ": dataset " + what + " is not a fixed-length string array (of at most " +
                                 std::to_string(kMaxShardPathLength) + " bytes)");
      // H5S_ALL reads the whole dataset into `names`: it must hold exactly F strings (a longer one
      // overflowed the buffer: found by fuzz/shard_fuzz).
      const auto dims = DatasetDims(ds.get(), path, what);
      if (dims.size() != 1 || static_cast<int64_t>(dims[0]) != F)
        throw std::runtime_error(path + ": dataset " + what + " does not hold one name per frame (" +
                                 std::to_string(F) + ")");
      std::vector<char> names(static_cast<size_t>(F) * len);
      if (F > 0 && H5Dread(ds.get(), type.get(), H5S_ALL, H5S_ALL, H5P_DEFAULT, names.data()) < 0)
        throw std::runtime_error(path + ": cannot read dataset " + what + " (Fletcher32 checksum mismatch or I/O error)");
      const uint32_t stored = ReadScalarAttr<uint32_t>(ds.get(), "crc32", path, what);
      if (verify_checksums && Crc32(names.data(), names.size()) != stored)
        throw std::runtime_error(path + ": checksum mismatch in dataset " + what);
      crcs.push_back(stored);
      for (int64_t f = 0; f < F; ++f) {
        std::string s(&names[f * len], len);
        s.erase(std::find(s.begin(), s.end(), '\0'), s.end());
        m.source_files.push_back(s);
      }
    }
    try {
      m.Check();
    } catch (const std::exception& e) {
      throw std::runtime_error(path + ": " + where + ": inconsistent metadata: " + e.what());
    }
    content_crc = Crc32(crcs.data(), crcs.size() * sizeof(uint32_t), content_crc);
    impl_->drives.push_back(std::move(m));
    impl_->frame_crc.push_back(std::move(frame_crc));
    impl_->depth_crc.push_back(std::move(depth_crc));
  }
  if (verify_checksums && content_crc != impl_->content_crc)
    throw std::runtime_error(path + ": content checksum mismatch (attribute /content_crc32)");
}

ShardReader::~ShardReader() {
  if (impl_) {
    std::lock_guard<std::mutex> lock(Hdf5Mutex());
    impl_->file.Reset();
  }
}
ShardReader::ShardReader(ShardReader&&) noexcept = default;
ShardReader& ShardReader::operator=(ShardReader&&) noexcept = default;

const std::string& ShardReader::path() const { return impl_->path; }
const std::vector<DriveMeta>& ShardReader::drives() const { return impl_->drives; }
const nlohmann::json& ShardReader::config() const { return impl_->config; }
const std::string& ShardReader::rdvo_version() const { return impl_->version; }
const std::vector<std::string>& ShardReader::skipped_drives() const { return impl_->skipped_drives; }
int ShardReader::format_version() const { return impl_->format_version; }
int ShardReader::compression_level() const { return impl_->compression_level; }

cv::Mat ShardReader::ReadImage(size_t drive, int64_t frame) const {
  if (drive >= impl_->drives.size())
    throw std::out_of_range(impl_->path + ": drive " + std::to_string(drive) + " out of range");
  const DriveMeta& m = impl_->drives[drive];
  if (frame < 0 || frame >= m.num_frames())
    throw std::out_of_range(impl_->path + ": frame " + std::to_string(frame) + " out of range in drive " + m.name);
  cv::Mat image(m.height, m.width, CV_8UC(m.channels));
  const std::string what = "/" + DriveGroupName(drive) + "/frames";
  {
    std::lock_guard<std::mutex> lock(Hdf5Mutex());
    Hid ds = Check(H5Dopen2(impl_->file.get(), what.c_str(), H5P_DEFAULT), impl_->path, "open dataset " + what);
    ReadRow(ds.get(), frame,
            {0, static_cast<hsize_t>(m.height), static_cast<hsize_t>(m.width), static_cast<hsize_t>(m.channels)},
            H5T_NATIVE_UINT8, image.data, impl_->path, "dataset " + what + " frame " + std::to_string(frame));
  }
  if (impl_->verify && Crc32(image.data, image.total() * m.channels) != impl_->frame_crc[drive][frame])
    throw std::runtime_error(impl_->path + ": checksum mismatch in dataset " + what + " frame " + std::to_string(frame));
  if (m.channels == 3) return image;
  cv::Mat rgb;
  cv::cvtColor(image, rgb, cv::COLOR_GRAY2RGB);
  return rgb;
}

cv::Mat ShardReader::ReadDepth(size_t drive, int64_t frame) const {
  if (drive >= impl_->drives.size())
    throw std::out_of_range(impl_->path + ": drive " + std::to_string(drive) + " out of range");
  const DriveMeta& m = impl_->drives[drive];
  if (!m.has_depth) return {};
  if (frame < 0 || frame >= m.num_frames())
    throw std::out_of_range(impl_->path + ": frame " + std::to_string(frame) + " out of range in drive " + m.name);
  cv::Mat raw(m.height, m.width, CV_16U);
  const std::string what = "/" + DriveGroupName(drive) + "/depth";
  {
    std::lock_guard<std::mutex> lock(Hdf5Mutex());
    Hid ds = Check(H5Dopen2(impl_->file.get(), what.c_str(), H5P_DEFAULT), impl_->path, "open dataset " + what);
    ReadRow(ds.get(), frame, {0, static_cast<hsize_t>(m.height), static_cast<hsize_t>(m.width)}, H5T_NATIVE_UINT16,
            raw.data, impl_->path, "dataset " + what + " frame " + std::to_string(frame));
  }
  if (impl_->verify && Crc32(raw.data, raw.total() * 2) != impl_->depth_crc[drive][frame])
    throw std::runtime_error(impl_->path + ": checksum mismatch in dataset " + what + " frame " + std::to_string(frame));
  cv::Mat depth;
  raw.convertTo(depth, CV_32F, 1.0 / kDepthScale);
  return depth;
}

void ShardReader::VerifyAll() const {
  // Re-open with verification on: checks every small dataset, then every frame and depth map.
  ShardReader checked(impl_->path, /*verify_checksums=*/true);
  for (size_t d = 0; d < checked.drives().size(); ++d) {
    for (int64_t f = 0; f < checked.drives()[d].num_frames(); ++f) {
      checked.ReadImage(d, f);
      checked.ReadDepth(d, f);
    }
  }
}

std::string ShardReader::ContentChecksum() const { return HexCrc(impl_->content_crc); }

}  // namespace rdvo::preprocess
