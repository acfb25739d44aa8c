#include "train/checkpoint_dir.h"

#include <glog/logging.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <stdexcept>
#include <vector>

#include "common/fault_hooks.h"

namespace rdvo::train {
namespace fs = std::filesystem;

namespace {

// A complete checkpoint in an out dir: a `ckpt-N` dir with trainer_state.json, or a `.ckpt-N.old` one
// left by a kill while a checkpoint of the same step was being replaced.
struct CompleteCheckpoint {
  long long step = 0;
  bool is_old = false;
  fs::path path;
};

std::vector<CompleteCheckpoint> CompleteCheckpoints(const fs::path& out) {
  const std::regex re(R"((\.)?ckpt-(\d+)(\.old)?)");
  std::vector<CompleteCheckpoint> found;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(out, ec)) {
    std::smatch m;
    const std::string n = e.path().filename().string();
    if (!std::regex_match(n, m, re) || m[1].matched != m[3].matched) continue;
    if (!fs::exists(e.path() / "trainer_state.json")) continue;
    found.push_back({std::stoll(m[2]), m[3].matched, e.path()});
  }
  return found;
}

// The newest complete checkpoint in `out` (a `ckpt-N` before a `.ckpt-N.old` of the same step), or ""
// when there is none.
std::string NewestCompleteCheckpoint(const fs::path& out) {
  const CompleteCheckpoint* best = nullptr;
  const auto found = CompleteCheckpoints(out);
  for (const auto& c : found)
    if (!best || c.step > best->step || (c.step == best->step && best->is_old && !c.is_old)) best = &c;
  return best ? best->path.string() : std::string();
}

// The first line of `out`/latest ("" when there is no such file).
std::string LatestName(const fs::path& out) {
  std::ifstream in(out / "latest");
  std::string name;
  std::getline(in, name);
  return name;
}

// fsync of every regular file directly inside `dir`, then of `dir` (checkpoint dirs are flat).
void SyncFlatDirectory(const fs::path& dir) {
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file()) files.push_back(e.path());
  for (const auto& f : files) files::SyncFile(f.string());
  files::SyncDirectory(dir.string());
}

}  // namespace

std::string CheckpointName(int64_t step) {
  char name[64];
  std::snprintf(name, sizeof(name), "ckpt-%08lld", static_cast<long long>(step));
  return name;
}

std::string ResolveCheckpoint(const std::string& path) {
  const fs::path p(path);
  if (fs::exists(p / "trainer_state.json")) return p.string();
  if (fs::exists(p / "latest")) {
    const std::string name = LatestName(p);
    if (name.empty()) throw std::runtime_error((p / "latest").string() + ": empty");
    const fs::path dir = p / name;
    if (fs::exists(dir / "trainer_state.json")) return dir.string();
    // Only possible after a kill between the two renames of a same-step replacement (or after someone
    // deleted the dir): take the newest complete checkpoint instead.
    const std::string fallback = NewestCompleteCheckpoint(p);
    if (fallback.empty())
      throw std::runtime_error((p / "latest").string() + " names " + dir.string() +
                               ", which has no trainer_state.json, and " + p.string() +
                               " holds no other complete checkpoint");
    LOG(WARNING) << (p / "latest").string() << " names " << dir.string()
                 << ", which is not a complete checkpoint; resuming from " << fallback << " instead";
    return fallback;
  }
  throw std::runtime_error("no training checkpoint at " + path +
                           " (expected a checkpoint directory with trainer_state.json, or an output directory "
                           "with a `latest` file)");
}

void RemoveStaleCheckpointTemps(const std::string& out_dir) {
  const std::regex stale(R"(\.ckpt-\d+\.(tmp|del))");
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(out_dir, ec))
    if (std::regex_match(e.path().filename().string(), stale)) fs::remove_all(e.path(), ec);
}

std::vector<std::string> PruneCheckpoints(const std::string& out_dir, int keep) {
  if (keep < 1) throw std::invalid_argument("PruneCheckpoints: keep must be >= 1");
  const fs::path out(out_dir);
  const std::string named = LatestName(out);
  std::vector<std::pair<long long, std::string>> complete;
  for (const auto& c : CompleteCheckpoints(out))
    if (!c.is_old) complete.emplace_back(c.step, c.path.filename().string());
  std::sort(complete.begin(), complete.end());
  std::vector<std::string> deleted;
  std::error_code ec;
  size_t remaining = complete.size();
  for (const auto& [step, name] : complete) {
    if (remaining <= static_cast<size_t>(keep)) break;
    if (name == named) continue;  // `latest` names it: never deleted (even when it is not the newest)
    const fs::path doomed = out / ("." + name + ".del");
    fs::remove_all(doomed, ec);
    fs::rename(out / name, doomed, ec);
    if (ec) {
      LOG(WARNING) << "cannot remove old checkpoint " << (out / name).string() << ": " << ec.message();
      continue;
    }
    fs::remove_all(doomed, ec);
    deleted.push_back(name);
    --remaining;
  }
  return deleted;
}

std::string CommitCheckpoint(const std::string& out_dir, int64_t step, CheckpointOrder order,
                             const std::function<void(const std::string& dir, files::Durability)>& write) {
  const std::string name = CheckpointName(step);
  const fs::path out(out_dir), final_dir = out / name, tmp = out / ("." + name + ".tmp");
  const files::Durability durability =
      order == CheckpointOrder::kDurableFirst ? files::Durability::kSync : files::Durability::kNoSync;
  std::error_code ec;
  try {
    fs::remove_all(tmp, ec);
    fs::create_directories(tmp);
    write(tmp.string(), durability);
    const fs::path old = out / ("." + name + ".old");
    const bool replacing = fs::exists(final_dir);
    if (replacing) {
      fs::remove_all(old, ec);
      fs::rename(final_dir, old);
    }
    // kDurableFirst: every file inside was fsync'd when written; this syncs the dir's entries, renames
    // it and syncs out_dir, so `latest` can never name a checkpoint that a power loss would take back.
    files::CommitDirectory(tmp.string(), final_dir.string(), durability);
    fault::PausePoint("ckpt-latest");  // test hook: the new dir is complete, `latest` is not updated yet
    files::WriteFileAtomic((out / "latest").string(), name + "\n", durability);
    if (replacing) fs::remove_all(old, ec);
  } catch (const std::exception& e) {
    fs::remove_all(tmp, ec);
    throw std::runtime_error("cannot write checkpoint " + final_dir.string() + ": " + e.what() +
                             " (the previous checkpoints and `latest` are unchanged)");
  }
  if (order == CheckpointOrder::kVisibleFirst) {
    fault::PausePoint("ckpt-flush");  // test hook: complete and named by `latest`, nothing fsync'd yet
    try {
      SyncFlatDirectory(final_dir);
      files::SyncFile((out / "latest").string());
      files::SyncDirectory(out.string());
    } catch (const std::exception& e) {
      throw std::runtime_error("checkpoint " + final_dir.string() + " is in place but could not be flushed to disk: " +
                               e.what());
    }
  }
  return final_dir.string();
}

}  // namespace rdvo::train
