#include "terrafe/models/alpaca_model.h"

#include <cmath>
#include <cstring>
#include <regex>
#include <stdexcept>

#include <Eigen/Cholesky>

#include "terrafe/core/body_frame.h"
#include "terrafe/core/file_io.h"
#include "terrafe/core/hash.h"

namespace terrafe::models {
namespace fs = std::filesystem;

namespace {

constexpr std::uintmax_t kMaxManifestBytes = 1 << 20;

std::vector<int> Widths(const AlpacaModel& m) {
  std::vector<int> w{ModelConfig::kInputDim};
  w.insert(w.end(), m.hidden.begin(), m.hidden.end());
  w.push_back(m.feature_dim);
  return w;
}

std::string WeightsName(long step) { return "alpaca-" + std::to_string(step) + ".bin"; }

}  // namespace

long AlpacaModel::NumValues() const {
  const auto w = Widths(*this);
  long n = 0;
  for (std::size_t l = 0; l + 1 < w.size(); ++l) n += static_cast<long>(w[l + 1]) * (w[l] + 1);
  return n + static_cast<long>(feature_dim) * kStateDim + static_cast<long>(feature_dim) * feature_dim + kStateDim;
}

void AlpacaModel::Check() const {
  if (feature_dim < 1 || feature_dim > kMaxAlpacaFeatures) {
    throw std::invalid_argument("ALPaCA model: feature_dim " + std::to_string(feature_dim) + " not in [1, " +
                                std::to_string(kMaxAlpacaFeatures) + "]");
  }
  const auto w = Widths(*this);
  if (features.layers.size() + 1 != w.size()) {
    throw std::invalid_argument("ALPaCA model: the feature network has " + std::to_string(features.layers.size()) +
                                " layers, hidden implies " + std::to_string(w.size() - 1));
  }
  for (std::size_t l = 0; l < features.layers.size(); ++l) {
    const auto& layer = features.layers[l];
    if (layer.weight.rows() != w[l + 1] || layer.weight.cols() != w[l] || layer.bias.size() != w[l + 1]) {
      throw std::invalid_argument("ALPaCA model: feature layer " + std::to_string(l) + " has shape [" +
                                  std::to_string(layer.weight.rows()) + ", " + std::to_string(layer.weight.cols()) +
                                  "], expected [" + std::to_string(w[l + 1]) + ", " + std::to_string(w[l]) + "]");
    }
    if (!layer.weight.allFinite() || !layer.bias.allFinite()) {
      throw std::invalid_argument("ALPaCA model: feature layer " + std::to_string(l) + " is not finite");
    }
  }
  if (prior_mean.rows() != feature_dim || prior_mean.cols() != kStateDim) {
    throw std::invalid_argument("ALPaCA model: prior mean is " + std::to_string(prior_mean.rows()) + " x " +
                                std::to_string(prior_mean.cols()) + ", expected " + std::to_string(feature_dim) + " x 6");
  }
  if (prior_precision.rows() != feature_dim || prior_precision.cols() != feature_dim) {
    throw std::invalid_argument("ALPaCA model: prior precision is " + std::to_string(prior_precision.rows()) + " x " +
                                std::to_string(prior_precision.cols()) + ", expected " + std::to_string(feature_dim) +
                                " x " + std::to_string(feature_dim));
  }
  if (!prior_mean.allFinite() || !prior_precision.allFinite() || !noise_variance.allFinite()) {
    throw std::invalid_argument("ALPaCA model: prior or noise is not finite");
  }
  const double asym = (prior_precision - prior_precision.transpose()).cwiseAbs().maxCoeff();
  if (asym > 1e-9 * std::max(1.0, prior_precision.cwiseAbs().maxCoeff())) {
    throw std::invalid_argument("ALPaCA model: prior precision is not symmetric (max |Λ0 - Λ0ᵀ| = " +
                                std::to_string(asym) + ")");
  }
  if (Eigen::LLT<Eigen::MatrixXd>(prior_precision).info() != Eigen::Success) {
    throw std::invalid_argument("ALPaCA model: prior precision is not positive definite");
  }
  if ((noise_variance.array() <= 0.0).any()) throw std::invalid_argument("ALPaCA model: a noise variance is <= 0");
}

Eigen::VectorXd AlpacaModel::Features(const StateArray& state, const CommandArray& command, double dt) const {
  if (!(dt > 0.0) || !std::isfinite(dt) || !std::isfinite(command[0]) || !std::isfinite(command[1])) {
    throw std::invalid_argument("AlpacaModel::Features: dt must be > 0 and the command finite");
  }
  const StateArray s = ModelFrameState(state);
  RowMatrixXf input(1, ModelConfig::kInputDim);
  for (int c = 0; c < kStateDim; ++c) input(0, c) = static_cast<float>(s[c]);
  input(0, 6) = static_cast<float>(command[0]);
  input(0, 7) = static_cast<float>(command[1]);
  const RowMatrixXf phi = features.Forward(input);
  Eigen::VectorXd psi = phi.row(0).transpose().cast<double>() * dt;
  if (!psi.allFinite()) throw std::invalid_argument("AlpacaModel::Features: the state or command is not finite");
  return psi;
}

void WriteAlpacaModel(const fs::path& dir, const AlpacaModel& model) {
  model.Check();
  std::vector<double> values;
  values.reserve(static_cast<std::size_t>(model.NumValues()));
  for (const auto& layer : model.features.layers) {
    for (long r = 0; r < layer.weight.rows(); ++r) {
      for (long c = 0; c < layer.weight.cols(); ++c) values.push_back(layer.weight(r, c));
    }
    for (long r = 0; r < layer.bias.size(); ++r) values.push_back(layer.bias(r));
  }
  for (long r = 0; r < model.feature_dim; ++r) {
    for (int c = 0; c < kStateDim; ++c) values.push_back(model.prior_mean(r, c));
  }
  for (long r = 0; r < model.feature_dim; ++r) {
    for (long c = 0; c < model.feature_dim; ++c) values.push_back(model.prior_precision(r, c));
  }
  for (int c = 0; c < kStateDim; ++c) values.push_back(model.noise_variance(c));
  static_assert(sizeof(double) == 8);
  std::string bytes(values.size() * sizeof(double), '\0');
  std::memcpy(bytes.data(), values.data(), bytes.size());  // little-endian hosts only (x86-64, aarch64)
  fs::create_directories(dir);
  const std::string weights = WeightsName(model.step);
  WriteFileAtomically(dir / weights, bytes);
  const nlohmann::json manifest = {{"format", kAlpacaFormatName},
                                   {"format_version", kAlpacaFormatVersion},
                                   {"hidden", model.hidden},
                                   {"activation", ToString(model.activation)},
                                   {"feature_dim", model.feature_dim},
                                   {"step", model.step},
                                   {"training", model.training},
                                   {"data_fingerprint", model.data_fingerprint},
                                   {"weights_file", weights},
                                   {"weights_bytes", static_cast<long>(bytes.size())},
                                   {"weights_sha256", Sha256Hex(bytes)}};
  WriteFileAtomically(dir / kAlpacaManifestName, manifest.dump(2) + "\n");
  static const std::regex kOld(R"(alpaca-\d+\.bin)");
  for (const auto& entry : fs::directory_iterator(dir)) {
    const auto name = entry.path().filename().string();
    if (name != weights && std::regex_match(name, kOld)) fs::remove(entry.path());
  }
}

namespace {

fs::path ResolveAlpacaDir(const fs::path& path) {
  std::error_code ec;
  if (fs::is_regular_file(path, ec)) {
    if (path.filename() == kAlpacaManifestName) return path.parent_path().empty() ? fs::path(".") : path.parent_path();
    throw AlpacaModelError(path.string() + ": not an ALPaCA model (expected a folder or its " +
                           std::string(kAlpacaManifestName) + ")");
  }
  if (!fs::exists(path, ec)) throw AlpacaModelError(path.string() + ": no such file or folder");
  for (const fs::path& dir : {path, path / "checkpoint"}) {
    if (fs::exists(dir / kAlpacaManifestName, ec)) return dir;
  }
  for (const fs::path& dir : {path, path / "checkpoint"}) {
    if (fs::exists(dir / "model.json", ec) || fs::exists(dir / "manifest.json", ec)) {
      throw AlpacaModelError(dir.string() + ": holds an FE / NODE model, not an ALPaCA one (no " +
                             std::string(kAlpacaManifestName) + "); train one with `terrafe train --model alpaca`");
    }
  }
  throw AlpacaModelError(path.string() + ": not an ALPaCA model folder (no " + std::string(kAlpacaManifestName) +
                         " in it or in checkpoint/)");
}

}  // namespace

AlpacaModel LoadAlpacaModel(const fs::path& path) {
  const fs::path dir = ResolveAlpacaDir(path);
  const fs::path manifest_path = dir / kAlpacaManifestName;
  const std::string where = manifest_path.string();
  auto fail = [&](const std::string& field, const std::string& why) {
    return AlpacaModelError(where + ": field '" + field + "': " + why);
  };
  std::error_code ec;
  if (!fs::is_regular_file(manifest_path, ec) || fs::file_size(manifest_path, ec) > kMaxManifestBytes) {
    throw AlpacaModelError(where + ": must be a regular file of at most 1 MiB");
  }
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(ReadFile(manifest_path));
  } catch (const nlohmann::json::exception& e) {
    throw AlpacaModelError(where + ": malformed JSON: " + e.what());
  } catch (const IoError& e) {
    throw AlpacaModelError(e.what());
  }
  if (!json.is_object()) throw AlpacaModelError(where + ": must be a JSON object");
  for (const char* key : {"format", "format_version", "hidden", "activation", "feature_dim", "step", "weights_file",
                          "weights_bytes", "weights_sha256"}) {
    if (!json.contains(key)) throw fail(key, "missing");
  }
  if (json["format"] != kAlpacaFormatName) throw fail("format", json["format"].dump() + ", expected \"" + kAlpacaFormatName + "\"");
  if (!json["format_version"].is_number_integer() || json["format_version"].get<long>() != kAlpacaFormatVersion) {
    throw fail("format_version", json["format_version"].dump() + ", this build reads " + std::to_string(kAlpacaFormatVersion));
  }
  AlpacaModel model;
  const auto& hidden = json["hidden"];
  if (!hidden.is_array() || hidden.size() > static_cast<std::size_t>(ModelConfig::kMaxHiddenLayers)) {
    throw fail("hidden", "must be an array of at most " + std::to_string(ModelConfig::kMaxHiddenLayers) + " widths");
  }
  model.hidden.clear();
  for (const auto& w : hidden) {
    if (!w.is_number_integer() || w.get<long>() < 1 || w.get<long>() > ModelConfig::kMaxWidth) {
      throw fail("hidden", w.dump() + " is not a width in [1, " + std::to_string(ModelConfig::kMaxWidth) + "]");
    }
    model.hidden.push_back(w.get<int>());
  }
  try {
    model.activation = ParseActivation(json["activation"].get<std::string>());
  } catch (const std::exception& e) {
    throw fail("activation", e.what());
  }
  const auto& m = json["feature_dim"];
  if (!m.is_number_integer() || m.get<long>() < 1 || m.get<long>() > kMaxAlpacaFeatures) {
    throw fail("feature_dim", m.dump() + " not in [1, " + std::to_string(kMaxAlpacaFeatures) + "]");
  }
  model.feature_dim = m.get<int>();
  if (!json["step"].is_number_integer() || json["step"].get<long>() < 0) throw fail("step", "must be an integer >= 0");
  model.step = json["step"].get<long>();
  model.training = json.value("training", nlohmann::json::object());
  model.data_fingerprint = json.value("data_fingerprint", std::string());
  if (!json["weights_file"].is_string()) throw fail("weights_file", "must be a string");
  const std::string file = json["weights_file"].get<std::string>();
  static const std::regex kName(R"(alpaca-\d+\.bin)");
  if (!std::regex_match(file, kName)) throw fail("weights_file", "'" + file + "' is not alpaca-<step>.bin");
  const long expected = model.NumValues() * 8;
  if (!json["weights_bytes"].is_number_integer() || json["weights_bytes"].get<long>() != expected) {
    throw fail("weights_bytes", json["weights_bytes"].dump() + " but hidden/feature_dim imply " + std::to_string(expected));
  }
  const fs::path weights_path = dir / file;
  if (fs::is_symlink(weights_path, ec) || !fs::is_regular_file(weights_path, ec)) {
    throw AlpacaModelError(weights_path.string() + ": missing or not a regular file");
  }
  if (static_cast<long>(fs::file_size(weights_path, ec)) != expected) {
    throw AlpacaModelError(weights_path.string() + ": has " + std::to_string(fs::file_size(weights_path, ec)) +
                           " bytes, " + where + " implies " + std::to_string(expected) + " (a truncated or foreign file)");
  }
  const std::string bytes = ReadFile(weights_path);
  const std::string hash = Sha256Hex(bytes);
  if (!json["weights_sha256"].is_string() || hash != json["weights_sha256"].get<std::string>()) {
    throw AlpacaModelError(weights_path.string() + ": corrupted or tampered with (SHA-256 " + hash + ", " + where +
                           " says " + json["weights_sha256"].dump() + ")");
  }
  std::vector<double> v(static_cast<std::size_t>(model.NumValues()));
  std::memcpy(v.data(), bytes.data(), bytes.size());
  std::size_t i = 0;
  const auto w = Widths(model);
  model.features.activation = model.activation;
  for (std::size_t l = 0; l + 1 < w.size(); ++l) {
    DenseLayer layer;
    layer.weight.resize(w[l + 1], w[l]);
    layer.bias.resize(w[l + 1]);
    for (long r = 0; r < layer.weight.rows(); ++r) {
      for (long c = 0; c < layer.weight.cols(); ++c) layer.weight(r, c) = static_cast<float>(v[i++]);
    }
    for (long r = 0; r < layer.bias.size(); ++r) layer.bias(r) = static_cast<float>(v[i++]);
    model.features.layers.push_back(std::move(layer));
  }
  model.prior_mean.resize(model.feature_dim, kStateDim);
  for (long r = 0; r < model.feature_dim; ++r) {
    for (int c = 0; c < kStateDim; ++c) model.prior_mean(r, c) = v[i++];
  }
  model.prior_precision.resize(model.feature_dim, model.feature_dim);
  for (long r = 0; r < model.feature_dim; ++r) {
    for (long c = 0; c < model.feature_dim; ++c) model.prior_precision(r, c) = v[i++];
  }
  for (int c = 0; c < kStateDim; ++c) model.noise_variance(c) = v[i++];
  try {
    model.Check();
  } catch (const std::invalid_argument& e) {
    throw AlpacaModelError(weights_path.string() + ": " + e.what());
  }
  return model;
}

}  // namespace terrafe::models
