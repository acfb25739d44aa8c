// File-access property lists and open-failure messages for every HDF5 file rdvo touches (hdf5_access.h).
#include "preprocess/hdf5_access.h"

#include <cstdlib>
#include <stdexcept>

namespace rdvo::preprocess {
namespace {

// H5Pset_file_locking arrived in 1.10.7 and 1.12.1.
#if H5_VERSION_GE(1, 12, 1) || (H5_VERS_MAJOR == 1 && H5_VERS_MINOR == 10 && H5_VERS_RELEASE >= 7)
#define RDVO_HDF5_HAS_FILE_LOCKING_FAPL 1
#else
#define RDVO_HDF5_HAS_FILE_LOCKING_FAPL 0
#endif

// True when the error stack of the call that just failed holds HDF5's "unable to lock file".
bool LockWasRefused() {
  bool refused = false;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned, const H5E_error2_t* e, void* data) -> herr_t {
        if (e->min_num == H5E_CANTLOCKFILE) *static_cast<bool*>(data) = true;
        return 0;
      },
      &refused);
  return refused;
}

}  // namespace

hid_t Hdf5FileAccess(Hdf5Access access, const std::string& file) {
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  if (fapl < 0) throw std::runtime_error(file + ": HDF5 error: cannot create a file-access property list");
#if RDVO_HDF5_HAS_FILE_LOCKING_FAPL
  const bool lock = access == Hdf5Access::kWrite;
  if (H5Pset_file_locking(fapl, lock, /*ignore_when_disabled=*/true) < 0) {
    H5Pclose(fapl);
    throw std::runtime_error(file + ": HDF5 error: cannot set the file-locking property");
  }
#else
  (void)access;
#endif
  return fapl;
}

std::string Hdf5OsCause() {
  std::string cause;
  H5Ewalk2(
      H5E_DEFAULT, H5E_WALK_UPWARD,
      [](unsigned, const H5E_error2_t* e, void* data) -> herr_t {
        auto* out = static_cast<std::string*>(data);
        if (!out->empty() || !e->desc) return 0;
        const std::string d = e->desc;
        const std::string key = "error message = '";
        const auto a = d.find(key);
        if (a == std::string::npos) return 0;
        const auto b = d.find('\'', a + key.size());
        *out = d.substr(a + key.size(), b == std::string::npos ? std::string::npos : b - a - key.size());
        return 0;
      },
      &cause);
  return cause.empty() ? std::string() : " (" + cause + ")";
}

std::string Hdf5OpenFailure(const std::string& what, const std::string& usual_cause) {
  const std::string cause = Hdf5OsCause();
  if (!LockWasRefused()) return what + usual_cause + cause;
  const char* env = std::getenv("HDF5_USE_FILE_LOCKING");
  const std::string set = env ? std::string(" (HDF5_USE_FILE_LOCKING is set to '") + env + "')" : "";
  return what + ": the file system refused HDF5's file lock" + cause + set +
         "; on a file system without locks set HDF5_USE_FILE_LOCKING=FALSE";
}

}  // namespace rdvo::preprocess
