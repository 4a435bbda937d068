#include "terrafe/models/maml_model.h"

#include <cmath>

#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"

namespace terrafe::models {
namespace fs = std::filesystem;

bool MamlSettings::IsValid(std::string* error) const {
  OptionsChecker check("MamlSettings");
  check.Require(inner_steps >= 0 && inner_steps <= 1000, "inner_steps", inner_steps, "must be in [0, 1000]");
  check.Require(inner_lr > 0.0 && std::isfinite(inner_lr), "inner_lr", inner_lr, "must be > 0");
  check.Require(window >= 1 && window <= 100000, "window", window, "must be in [1, 100000]");
  check.Require(loss_weights.allFinite() && (loss_weights.array() > 0.0).all(), "loss_weights", "[...]",
                "must be 6 finite values > 0");
  return check.Finish(error);
}

void WriteMamlSettings(const fs::path& dir, const MamlSettings& s) {
  Validate(s);
  const RuntimeModel node = LoadModel(dir);
  const nlohmann::json json = {{"format", kMamlFormatName},
                               {"format_version", kMamlFormatVersion},
                               {"inner_steps", s.inner_steps},
                               {"inner_lr", s.inner_lr},
                               {"window", s.window},
                               {"first_order", s.first_order},
                               {"loss_weights", std::vector<double>(s.loss_weights.data(), s.loss_weights.data() + 6)},
                               {"weights_sha256", node.manifest.weights_sha256},
                               {"training", s.training},
                               {"data_fingerprint", s.data_fingerprint}};
  WriteFileAtomically(dir / kMamlManifestName, json.dump(2) + "\n");
}

MamlModel LoadMamlModel(const fs::path& path) {
  std::error_code ec;
  fs::path dir;
  if (fs::is_regular_file(path, ec) && path.filename() == kMamlManifestName) {
    dir = path.parent_path().empty() ? fs::path(".") : path.parent_path();
  } else {
    for (const fs::path& d : {path, path / "checkpoint"}) {
      if (fs::exists(d / kMamlManifestName, ec)) {
        dir = d;
        break;
      }
    }
  }
  if (dir.empty()) {
    throw RuntimeModelError(path.string() + ": not a MAML model (no " + std::string(kMamlManifestName) +
                            " in it or in checkpoint/); train one with `terrafe train --model maml`");
  }
  const fs::path file = dir / kMamlManifestName;
  auto fail = [&](const std::string& field, const std::string& why) {
    return RuntimeModelError(file.string() + ": field '" + field + "': " + why);
  };
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(ReadFile(file));
  } catch (const nlohmann::json::exception& e) {
    throw RuntimeModelError(file.string() + ": malformed JSON: " + e.what());
  } catch (const IoError& e) {
    throw RuntimeModelError(e.what());
  }
  if (!json.is_object()) throw RuntimeModelError(file.string() + ": must be a JSON object");
  if (json.value("format", std::string()) != kMamlFormatName) throw fail("format", "expected \"terrafe-maml\"");
  if (json.value("format_version", -1) != kMamlFormatVersion) throw fail("format_version", "this build reads 1");
  MamlSettings s;
  try {
    s.inner_steps = json.at("inner_steps").get<int>();
    s.inner_lr = json.at("inner_lr").get<double>();
    s.window = json.at("window").get<int>();
    s.first_order = json.at("first_order").get<bool>();
    const auto w = json.at("loss_weights").get<std::vector<double>>();
    if (w.size() != 6) throw fail("loss_weights", "must hold 6 numbers");
    for (int c = 0; c < 6; ++c) s.loss_weights[c] = w[static_cast<std::size_t>(c)];
    s.training = json.value("training", nlohmann::json::object());
    s.data_fingerprint = json.value("data_fingerprint", std::string());
  } catch (const nlohmann::json::exception& e) {
    throw RuntimeModelError(file.string() + ": " + e.what());
  }
  std::string error;
  if (!s.IsValid(&error)) throw RuntimeModelError(file.string() + ": " + error);
  MamlModel model{LoadModel(dir), s};
  if (model.node.manifest.model.kind != ModelKind::kNeuralOde) {
    throw RuntimeModelError(dir.string() + ": the runtime model beside maml.json is a '" +
                            ToString(model.node.manifest.model.kind) + "', MAML needs a node");
  }
  if (json.value("weights_sha256", std::string()) != model.node.manifest.weights_sha256) {
    throw fail("weights_sha256", "does not match the runtime model in " + dir.string() +
                                     " (the model was replaced after meta-training)");
  }
  return model;
}

}  // namespace terrafe::models
