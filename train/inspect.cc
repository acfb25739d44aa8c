#include "train/inspect.h"

#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "model/checkpoint.h"
#include "train/trainer.h"

namespace rdvo::train {
namespace fs = std::filesystem;
using json = nlohmann::json;

namespace {
int64_t Count(const torch::nn::Module& m) {
  int64_t n = 0;
  for (const auto& p : m.parameters(true)) n += p.numel();
  return n;
}
}  // namespace

bool IsCheckpoint(const std::string& dir) {
  const fs::path p(dir);
  return (fs::exists(p / "model.pt") && fs::exists(p / "config.json")) || fs::exists(p / "latest");
}

int InspectCheckpoint(const std::string& path, bool as_json) {
  try {
    std::string dir = path;
    if (!fs::exists(fs::path(dir) / "model.pt") && fs::exists(fs::path(dir) / "latest")) dir = ResolveCheckpoint(path);
    const auto loaded = model::LoadModel(dir);
    json out;
    out["path"] = fs::absolute(dir).string();
    {
      std::ifstream in(fs::path(dir) / "config.json");
      out["config"] = json::parse(in);
    }
    out["parameters"] = {{"depth", Count(*loaded.depth)},
                         {"pose", Count(*loaded.pose)},
                         {"total", Count(*loaded.depth) + Count(*loaded.pose)}};
    const fs::path state_path = fs::path(dir) / "trainer_state.json";
    if (fs::exists(state_path)) {
      std::ifstream in(state_path);
      const json s = json::parse(in);
      for (const char* k : {"epoch", "step_in_epoch", "epoch_position", "global_step", "skipped_steps", "world",
                            "batch", "accumulate", "global_batch", "lr_scale"})
        if (s.contains(k)) out["training"][k] = s.at(k);
      json& t = out["training"];
      // Checkpoints from before issue 17: accumulate 1, the position from the step of the epoch.
      if (!t.contains("accumulate")) t["accumulate"] = 1;
      if (!t.contains("global_batch")) t["global_batch"] = t.value("world", 1) * t.value("batch", 1);
      if (!t.contains("epoch_position"))
        t["epoch_position"] = t.value("step_in_epoch", int64_t{0}) * t["global_batch"].get<int64_t>();
      if (s.contains("sampler") && s["sampler"].contains("dataset_size"))
        t["epoch_windows"] = s["sampler"]["dataset_size"];
      if (s.contains("last_metrics")) out["last_metrics"] = s.at("last_metrics");
    }
    const fs::path opt_path = fs::path(dir) / "optimizer.pt";
    if (fs::exists(opt_path)) {
      std::vector<torch::Tensor> params = loaded.depth->parameters();
      for (auto& p : loaded.pose->parameters()) params.push_back(p);
      // libtorch 1.13's Adam::load restores the moments but keeps the constructor's group options, so the
      // hyper-parameters shown are the checkpoint config's (the trainer builds its Adam from them).
      torch::optim::AdamOptions ao(1e-3);
      if (out.contains("config") && out["config"].contains("train")) {
        const json& t = out["config"]["train"];
        ao = torch::optim::AdamOptions(t.value("lr", 1e-3))
                 .betas({t.value("beta1", 0.9), t.value("beta2", 0.999)})
                 .eps(t.value("adam_eps", 1e-8));
      }
      torch::optim::Adam adam(params, ao);
      torch::serialize::InputArchive archive;
      archive.load_from(opt_path.string());
      adam.load(archive);
      int64_t states = 0, moments = 0, max_step = 0;
      for (const auto& kv : adam.state()) {
        const auto& st = static_cast<const torch::optim::AdamParamState&>(*kv.second);
        ++states;
        moments += st.exp_avg().numel() + st.exp_avg_sq().numel();
        max_step = std::max<int64_t>(max_step, st.step());
      }
      const auto& go = static_cast<const torch::optim::AdamOptions&>(adam.param_groups().at(0).options());
      out["optimizer"] = {{"type", "Adam"},
                          {"lr", go.lr()},
                          {"betas", {std::get<0>(go.betas()), std::get<1>(go.betas())}},
                          {"eps", go.eps()},
                          {"param_states", states},
                          {"moment_elements", moments},
                          {"step", max_step}};
    }
    if (as_json) {
      std::printf("%s\n", out.dump(2).c_str());
      return 0;
    }
    std::printf("checkpoint %s\n", out["path"].get<std::string>().c_str());
    const auto& m = out["config"]["model"];
    std::printf("model: %s  %dx%d  width_mult %g  norm %s  rotation %s\n", m.value("name", "?").c_str(),
                m.value("height", 0), m.value("width", 0), m.value("width_mult", 0.0), m.value("norm", "?").c_str(),
                m.value("rotation", "?").c_str());
    std::printf("parameters: depth %ld  pose %ld  total %ld\n", static_cast<long>(out["parameters"]["depth"].get<int64_t>()),
                static_cast<long>(out["parameters"]["pose"].get<int64_t>()),
                static_cast<long>(out["parameters"]["total"].get<int64_t>()));
    if (out["config"].contains("train")) std::printf("train config: %s\n", out["config"]["train"].dump().c_str());
    if (out.contains("training")) {
      const json& t = out["training"];
      std::printf("training: epoch %d  global step %ld  skipped steps %ld\n", t.value("epoch", 0),
                  static_cast<long>(t.value("global_step", int64_t{0})),
                  static_cast<long>(t.value("skipped_steps", int64_t{0})));
      std::printf("world size %d  global batch %ld (world %d x batch %d x accumulate %ld)\n", t.value("world", 0),
                  static_cast<long>(t.value("global_batch", int64_t{0})), t.value("world", 0), t.value("batch", 0),
                  static_cast<long>(t.value("accumulate", int64_t{1})));
      if (t.contains("epoch_windows"))
        std::printf("position in epoch %d: %ld of %ld windows done\n", t.value("epoch", 0),
                    static_cast<long>(t.value("epoch_position", int64_t{0})),
                    static_cast<long>(t["epoch_windows"].get<int64_t>()));
    }
    if (out.contains("last_metrics")) std::printf("last metrics: %s\n", out["last_metrics"].dump().c_str());
    if (out.contains("optimizer")) std::printf("optimizer: %s\n", out["optimizer"].dump().c_str());
    else std::printf("optimizer: none (model-only checkpoint)\n");
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rdvo inspect: %s: %s\n", path.c_str(), e.what());
    return 1;
  }
}

}  // namespace rdvo::train
