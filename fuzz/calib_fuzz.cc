// libFuzzer target: the calibration and timestamp readers of preprocess/calib.h. Any input must
// either parse or throw std::exception (the reader's "file:line: cause" error); nothing else.
#include <cstdint>
#include <exception>

#include "fuzz/fuzz_util.h"
#include "preprocess/calib.h"

using namespace rdvo::preprocess;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = rdvo::fuzz::WriteInput(data, size, "calib.txt");
  try {
    const KeyValueCalib calib = KeyValueCalib::Read(path);
    // The keys the KITTI raw / odometry readers ask for.
    for (const char* key : {"P_rect_02", "P0", "P2"}) {
      try {
        const Matrix34d P = calib.GetMatrix34(key);
        (void)IntrinsicsOfP(P);
        (void)RefFromRectifiedCam(P);
      } catch (const std::exception&) {
      }
    }
    for (const char* key : {"R", "R_rect_00"}) {
      try {
        (void)calib.GetMatrix3(key);
      } catch (const std::exception&) {
      }
    }
    try {
      (void)calib.Get("S_rect_02", 2);
      (void)calib.Get("T", 3);
    } catch (const std::exception&) {
    }
  } catch (const std::exception&) {
  }
  try {
    const FolderCalib calib = ReadFolderCalib(path);
    for (const auto& P : calib.P) (void)BaselineOfP(P);
  } catch (const std::exception&) {
  }
  try {
    (void)ReadKittiTimestamps(path);
  } catch (const std::exception&) {
  }
  try {
    (void)ReadTimesTxt(path);
  } catch (const std::exception&) {
  }
  return 0;
}
