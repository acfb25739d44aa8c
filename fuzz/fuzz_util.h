// Helpers shared by the libFuzzer targets: rdvo's parsers read files, so each input is written to a
// per-process scratch file (under $TMPDIR, /dev/shm when it exists) and parsed from there.
#pragma once

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

namespace rdvo::fuzz {

inline std::string& dir_for_cleanup() {
  static std::string dir;
  return dir;
}

// Path of this process's scratch file with the given name (the folder is created once).
inline std::string ScratchPath(const std::string& name) {
  static const std::string dir = [] {
    std::string base = "/dev/shm";
    if (!std::filesystem::is_directory(base)) base = std::filesystem::temp_directory_path().string();
    const std::string d = base + "/rdvo-fuzz-" + std::to_string(::getpid());
    dir_for_cleanup() = d;
    std::filesystem::create_directories(d);
    std::atexit([] {
      std::error_code ec;
      std::filesystem::remove_all(dir_for_cleanup(), ec);
    });
    return d;
  }();
  return dir + "/" + name;
}

// Writes the fuzz input to ScratchPath(name) and returns that path (aborts if the write fails:
// that is a broken fuzz setup, not a finding).
inline std::string WriteInput(const uint8_t* data, size_t size, const std::string& name) {
  const std::string path = ScratchPath(name);
  FILE* f = std::fopen(path.c_str(), "wb");
  if (!f || (size && std::fwrite(data, 1, size, f) != size) || std::fclose(f) != 0) {
    std::perror(path.c_str());
    std::abort();
  }
  return path;
}

}  // namespace rdvo::fuzz
