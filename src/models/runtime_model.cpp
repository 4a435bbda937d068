#include "terrafe/models/runtime_model.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>
#include <regex>

#include "terrafe/core/file_io.h"
#include "terrafe/core/hash.h"
#include "terrafe/core/memory.h"
#include "terrafe/models/checkpoint.h"
#include "terrafe/models/function_encoder.h"

namespace terrafe::models {
namespace fs = std::filesystem;
namespace {

constexpr std::size_t kFloatBytes = 4;
// A manifest is a few kB; larger files (or special files) are refused unread.
constexpr std::uintmax_t kMaxManifestBytes = 1 << 20;
static_assert(sizeof(float) == kFloatBytes && std::numeric_limits<float>::is_iec559);

std::string WeightsFileName(long step) { return "weights-" + std::to_string(step) + ".bin"; }

// Widths [8, hidden..., 6] of every basis network.
std::vector<int> LayerWidths(const ModelConfig& config) {
  std::vector<int> widths{ModelConfig::kInputDim};
  widths.insert(widths.end(), config.hidden.begin(), config.hidden.end());
  widths.push_back(ModelConfig::kOutputDim);
  return widths;
}

std::uint32_t ToLittleEndian(std::uint32_t v) {
  if constexpr (std::endian::native == std::endian::big) {
    v = ((v & 0xffu) << 24) | ((v & 0xff00u) << 8) | ((v >> 8) & 0xff00u) | (v >> 24);
  }
  return v;
}

void AppendFloat(std::string& out, float value) {
  const std::uint32_t bits = ToLittleEndian(std::bit_cast<std::uint32_t>(value));
  char bytes[kFloatBytes];
  std::memcpy(bytes, &bits, kFloatBytes);
  out.append(bytes, kFloatBytes);
}

float ReadFloat(const char* bytes) {
  std::uint32_t bits;
  std::memcpy(&bits, bytes, kFloatBytes);
  return std::bit_cast<float>(ToLittleEndian(bits));
}

// "basis 2, layer 0 weight[5][3]" / "... bias[5]": how messages name one parameter.
std::string ParameterName(std::size_t basis, std::size_t layer, const char* what, long row, long col = -1) {
  std::string name = "basis " + std::to_string(basis) + ", layer " + std::to_string(layer) + " " + what + "[" +
                     std::to_string(row) + "]";
  if (col >= 0) name += "[" + std::to_string(col) + "]";
  return name;
}

// Reads exactly `expected` bytes of a regular file, refusing anything else (symlinks,
// FIFOs, devices, another size), so a hostile manifest cannot make us read forever.
std::string ReadRegularFileExactly(const fs::path& path, long expected) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC | O_NOFOLLOW | O_NONBLOCK);
  if (fd < 0) {
    const int error = errno;
    if (error == ELOOP) throw RuntimeModelError(path.string() + ": weights file must be a regular file, not a symlink");
    throw RuntimeModelError(path.string() + ": cannot open weights file: " + std::strerror(error));
  }
  struct Closer {
    int fd;
    ~Closer() { ::close(fd); }
  } closer{fd};
  struct stat info {};
  if (::fstat(fd, &info) != 0) throw RuntimeModelError(path.string() + ": cannot stat: " + std::strerror(errno));
  if (!S_ISREG(info.st_mode)) throw RuntimeModelError(path.string() + ": weights file must be a regular file");
  if (info.st_size != expected) {
    throw RuntimeModelError(path.string() + ": weights file has " + std::to_string(info.st_size) +
                            " bytes, the manifest's architecture implies " + std::to_string(expected));
  }
  // The size matches the manifest, but a sparse file can be any size: memory first.
  RequireMemory(static_cast<std::uint64_t>(expected), path.string(), "the manifest's weights_bytes");
  std::string bytes(static_cast<std::size_t>(expected), '\0');
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::read(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) throw RuntimeModelError(path.string() + ": cannot read: " + std::strerror(errno));
    if (n == 0)
      throw RuntimeModelError(path.string() + ": file shrank while reading (" + std::to_string(done) + " of " +
                              std::to_string(expected) + " bytes)");
    done += static_cast<std::size_t>(n);
  }
  return bytes;
}

// Decodes the flat weights (layout: runtime_model.h), rejecting non-finite values.
std::vector<MlpWeights> DecodeWeights(const ModelConfig& config, const std::string& bytes, const fs::path& path) {
  const auto widths = LayerWidths(config);
  std::vector<MlpWeights> bases(static_cast<std::size_t>(config.NumNetworks()));
  std::size_t offset = 0;
  auto next = [&](std::size_t j, std::size_t l, const char* what, long row, long col) {
    const float value = ReadFloat(bytes.data() + offset);
    offset += kFloatBytes;
    if (!std::isfinite(value)) {
      throw RuntimeModelError(path.string() + ": non-finite weight " + std::to_string(value) + " at " +
                              ParameterName(j, l, what, row, col) + " (byte offset " +
                              std::to_string(offset - kFloatBytes) + ")");
    }
    return value;
  };
  for (std::size_t j = 0; j < bases.size(); ++j) {
    bases[j].activation = config.activation;
    for (std::size_t l = 0; l + 1 < widths.size(); ++l) {
      DenseLayer layer;
      layer.weight.resize(widths[l + 1], widths[l]);
      layer.bias.resize(widths[l + 1]);
      for (long r = 0; r < layer.weight.rows(); ++r) {
        for (long c = 0; c < layer.weight.cols(); ++c) layer.weight(r, c) = next(j, l, "weight", r, c);
      }
      for (long r = 0; r < layer.bias.size(); ++r) layer.bias[r] = next(j, l, "bias", r, -1);
      bases[j].layers.push_back(std::move(layer));
    }
  }
  return bases;
}

long ExpectedWeightsBytes(const ModelConfig& config) { return config.NumParameters() * static_cast<long>(kFloatBytes); }

}  // namespace

namespace {
// What definition_sha256 covers: the architecture and the prior.
nlohmann::json Definition(const nlohmann::json& manifest) {
  return nlohmann::json{{"model", manifest.at("model")}, {"prior", manifest.at("prior")}};
}
}  // namespace

nlohmann::json ToJson(const RuntimeManifest& manifest) {
  nlohmann::json json{{"format", kRuntimeFormatName},
                      {"format_version", manifest.format_version},
                      {"model", manifest.model},
                      {"step", manifest.step},
                      {"prior", {{"alpha", manifest.prior.alpha}, {"scenes", manifest.prior.scenes}}},
                      {"weights_file", manifest.weights_file},
                      {"weights_bytes", manifest.weights_bytes},
                      {"weights_sha256", manifest.weights_sha256}};
  if (manifest.format_version >= 2) json["definition_sha256"] = DefinitionHash(Definition(json));
  return json;
}

RuntimeManifest RuntimeManifestFromJson(const nlohmann::json& json, const std::string& source) {
  auto fail = [&](const std::string& field, const std::string& what) {
    return RuntimeModelError(source + ": field '" + field + "': " + what);
  };
  if (!json.is_object()) throw RuntimeModelError(source + ": not a JSON object");
  if (!json.contains("format") || json["format"] != kRuntimeFormatName) {
    throw fail("format", "not a terrafe runtime model (expected \"" + std::string(kRuntimeFormatName) + "\")");
  }
  static const std::vector<std::string> kFields = {"format",        "format_version", "model",
                                                   "step",          "prior",          "weights_file",
                                                   "weights_bytes", "weights_sha256", "definition_sha256"};
  for (const auto& [key, value] : json.items()) {
    if (std::find(kFields.begin(), kFields.end(), key) == kFields.end()) throw fail(key, "unknown field");
  }
  auto at = [&](const std::string& field) -> const nlohmann::json& {
    if (!json.contains(field)) throw fail(field, "missing");
    return json[field];
  };
  auto integer = [&](const std::string& field, long min, long max) {
    const auto& value = at(field);
    // Range-checked as a JSON integer before any conversion.
    bool ok = false;
    if (value.is_number_unsigned()) {
      ok = value.get<std::uint64_t>() <= static_cast<std::uint64_t>(max) &&
           value.get<std::uint64_t>() >= static_cast<std::uint64_t>(std::max(min, 0L));
    } else if (value.is_number_integer()) {
      ok = value.get<std::int64_t>() >= min && value.get<std::int64_t>() <= max;
    }
    if (!ok) {
      throw fail(field,
                 value.dump() + " must be an integer in [" + std::to_string(min) + ", " + std::to_string(max) + "]");
    }
    return value.get<long>();
  };
  RuntimeManifest manifest;
  manifest.format_version = static_cast<int>(integer("format_version", 0, 1 << 20));
  if (manifest.format_version < 1 || manifest.format_version > kRuntimeFormatVersion) {
    throw fail("format_version", std::to_string(manifest.format_version) + " is not supported (this build reads 1 to " +
                                     std::to_string(kRuntimeFormatVersion) + ")");
  }
  try {
    manifest.model = at("model").get<ModelConfig>();
  } catch (const RuntimeModelError&) {
    throw;
  } catch (const std::exception& e) {
    throw fail("model", e.what());
  }
  std::string error;
  if (!manifest.model.IsValid(&error)) throw fail("model", error);
  manifest.step = integer("step", 0, std::numeric_limits<int>::max());
  const auto& prior = at("prior");
  if (!prior.is_object() || !prior.contains("alpha") || !prior.contains("scenes") || prior.size() != 2) {
    throw fail("prior", "must be an object with exactly 'alpha' and 'scenes'");
  }
  if (!prior["alpha"].is_array()) throw fail("prior.alpha", "must be an array of numbers");
  const std::size_t k = static_cast<std::size_t>(manifest.model.num_bases);
  if (!prior["alpha"].empty() && prior["alpha"].size() != k) {
    throw fail("prior.alpha",
               "has " + std::to_string(prior["alpha"].size()) + " values, the model has k = " + std::to_string(k));
  }
  for (std::size_t i = 0; i < prior["alpha"].size(); ++i) {
    const auto& v = prior["alpha"][i];
    if (!v.is_number() || !std::isfinite(v.get<double>())) {
      throw fail("prior.alpha[" + std::to_string(i) + "]", v.dump() + " must be a finite number");
    }
    manifest.prior.alpha.push_back(v.get<double>());
  }
  if (!prior["scenes"].is_array()) throw fail("prior.scenes", "must be an array of strings");
  for (std::size_t i = 0; i < prior["scenes"].size(); ++i) {
    const auto& v = prior["scenes"][i];
    if (!v.is_string()) throw fail("prior.scenes[" + std::to_string(i) + "]", v.dump() + " must be a string");
    manifest.prior.scenes.push_back(v.get<std::string>());
  }
  if (!at("weights_file").is_string()) throw fail("weights_file", "must be a string");
  manifest.weights_file = json["weights_file"].get<std::string>();
  if (manifest.weights_file.empty() || manifest.weights_file == "." || manifest.weights_file == ".." ||
      manifest.weights_file.find('/') != std::string::npos || manifest.weights_file.find('\0') != std::string::npos) {
    throw fail("weights_file", "'" + manifest.weights_file + "' must be a plain file name inside the model folder");
  }
  // Bounded by the largest architecture the limits allow, so the size is checked before allocating.
  manifest.weights_bytes = integer("weights_bytes", 0, std::numeric_limits<long>::max() / 2);
  const long expected = ExpectedWeightsBytes(manifest.model);
  if (manifest.weights_bytes != expected) {
    throw fail("weights_bytes",
               std::to_string(manifest.weights_bytes) + " but the architecture implies " + std::to_string(expected));
  }
  if (!at("weights_sha256").is_string()) throw fail("weights_sha256", "must be a string");
  manifest.weights_sha256 = json["weights_sha256"].get<std::string>();
  static const std::regex kSha256(R"([0-9a-f]{64})");
  if (!std::regex_match(manifest.weights_sha256, kSha256)) {
    throw fail("weights_sha256", "must be 64 lower-case hex digits (SHA-256)");
  }
  // Version 2 records the hash of the definition; version 1 has none (and may not have one).
  if (manifest.format_version == 1) {
    if (json.contains("definition_sha256")) throw fail("definition_sha256", "unknown field in format version 1");
    return manifest;
  }
  if (!json.contains("definition_sha256")) {
    throw fail("definition_sha256", "missing (format version " + std::to_string(manifest.format_version) +
                                        " records the hash of 'model' and 'prior')");
  }
  if (!json["definition_sha256"].is_string() ||
      !std::regex_match(json["definition_sha256"].get<std::string>(), kSha256)) {
    throw fail("definition_sha256", "must be 64 lower-case hex digits (SHA-256)");
  }
  const std::string hash = DefinitionHash(Definition(json));
  if (json["definition_sha256"].get<std::string>() != hash) {
    throw fail("definition_sha256", "'model' or 'prior' was edited after the model was written (their SHA-256 is " +
                                        hash + ", the manifest says " + json["definition_sha256"].get<std::string>() +
                                        ")");
  }
  return manifest;
}

fs::path ResolveModelDir(const fs::path& path) {
  std::error_code ec;
  if (fs::is_regular_file(path, ec)) {
    if (path.filename() == kRuntimeManifestName) return path.parent_path().empty() ? fs::path(".") : path.parent_path();
    if (path.filename() == "manifest.json") {
      throw RuntimeModelError(path.string() + ": a LibTorch checkpoint manifest, not a runtime model; load " +
                              (path.parent_path() / kRuntimeManifestName).string() +
                              " (export it with `terrafe export " + path.parent_path().string() +
                              "` if it is missing)");
    }
    throw RuntimeModelError(path.string() + ": not a runtime model (expected a folder or its " +
                            std::string(kRuntimeManifestName) + ")");
  }
  if (!fs::exists(path, ec)) throw RuntimeModelError(path.string() + ": no such file or folder");
  for (const fs::path& dir : {path, path / "checkpoint"}) {
    if (fs::exists(dir / kRuntimeManifestName, ec)) return dir;
  }
  for (const fs::path& dir : {path, path / "checkpoint"}) {
    if (fs::exists(dir / "manifest.json", ec)) {
      throw RuntimeModelError(dir.string() + ": has a LibTorch checkpoint but no runtime model (" +
                              std::string(kRuntimeManifestName) + "); write one with `terrafe export " + path.string() +
                              "`");
    }
  }
  throw RuntimeModelError(path.string() + ": not a model folder (no " + std::string(kRuntimeManifestName) +
                          " in it or in checkpoint/)");
}

RuntimeModel LoadModel(const fs::path& path) {
  const fs::path dir = ResolveModelDir(path);
  const fs::path manifest_path = dir / kRuntimeManifestName;
  std::error_code ec;
  if (!fs::is_regular_file(manifest_path, ec) || fs::file_size(manifest_path, ec) > kMaxManifestBytes) {
    throw RuntimeModelError(manifest_path.string() + ": must be a regular file of at most " +
                            std::to_string(kMaxManifestBytes) + " bytes");
  }
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(ReadFile(manifest_path));
  } catch (const nlohmann::json::exception& e) {
    throw RuntimeModelError(manifest_path.string() + ": malformed JSON: " + e.what());
  } catch (const IoError& e) {
    throw RuntimeModelError(e.what());
  }
  RuntimeManifest manifest = RuntimeManifestFromJson(json, manifest_path.string());
  const fs::path weights_path = dir / manifest.weights_file;
  const std::string bytes = ReadRegularFileExactly(weights_path, manifest.weights_bytes);
  const std::string hash = Sha256Hex(bytes);
  if (hash != manifest.weights_sha256) {
    throw RuntimeModelError(weights_path.string() + ": corrupted or tampered with (SHA-256 " + hash + ", " +
                            manifest_path.string() + " says " + manifest.weights_sha256 + ")");
  }
  auto bases = DecodeWeights(manifest.model, bytes, weights_path);
  BasisSet basis_set(manifest.model, std::move(bases));
  return RuntimeModel{std::move(manifest), dir, std::move(basis_set)};
}

std::unique_ptr<DynamicsModel> MakeDynamicsModel(const RuntimeModel& model) {
  if (model.manifest.model.kind == ModelKind::kNeuralOde) return std::make_unique<NeuralOde>(model.bases);
  auto fe = std::make_unique<FunctionEncoder>(model.bases);
  const int k = fe->num_bases();
  const auto& alpha = model.manifest.prior.alpha;
  // Start at the prior: a zero α would be a model that predicts no motion at all.
  fe->SetCoefficients(alpha.empty() ? Eigen::VectorXd::Constant(k, 1.0 / k)
                                    : Eigen::Map<const Eigen::VectorXd>(alpha.data(), k).eval());
  return fe;
}

void WriteRuntimeModel(const fs::path& dir, const BasisSet& bases, long step, const ModelPrior& prior) {
  const ModelConfig& config = bases.config();
  if (!prior.alpha.empty() && prior.alpha.size() != static_cast<std::size_t>(config.num_bases)) {
    throw std::invalid_argument("WriteRuntimeModel: prior has " + std::to_string(prior.alpha.size()) +
                                " coefficients, the model has k = " + std::to_string(config.num_bases));
  }
  for (std::size_t i = 0; i < prior.alpha.size(); ++i) {
    if (!std::isfinite(prior.alpha[i])) {
      throw std::invalid_argument("WriteRuntimeModel: prior alpha[" + std::to_string(i) + "] is not finite");
    }
  }
  std::string bytes;
  bytes.reserve(static_cast<std::size_t>(ExpectedWeightsBytes(config)));
  std::vector<const MlpWeights*> networks;
  for (const auto& basis : bases.bases()) networks.push_back(&basis);
  if (bases.has_residual()) networks.push_back(&bases.residual());  // FE + Res: the residual last
  for (std::size_t j = 0; j < networks.size(); ++j) {
    const auto& layers = networks[j]->layers;
    for (std::size_t l = 0; l < layers.size(); ++l) {
      const auto& layer = layers[l];
      for (long r = 0; r < layer.weight.rows(); ++r) {
        for (long c = 0; c < layer.weight.cols(); ++c) {
          if (!std::isfinite(layer.weight(r, c))) {
            throw Error(dir.string() + ": refusing to write a non-finite weight at " +
                        ParameterName(j, l, "weight", r, c));
          }
          AppendFloat(bytes, layer.weight(r, c));
        }
      }
      for (long r = 0; r < layer.bias.size(); ++r) {
        if (!std::isfinite(layer.bias[r])) {
          throw Error(dir.string() + ": refusing to write a non-finite weight at " + ParameterName(j, l, "bias", r));
        }
        AppendFloat(bytes, layer.bias[r]);
      }
    }
  }
  RuntimeManifest manifest;
  manifest.model = config;
  manifest.step = step;
  manifest.prior = prior;
  manifest.weights_file = WeightsFileName(step);
  manifest.weights_bytes = static_cast<long>(bytes.size());
  manifest.weights_sha256 = Sha256Hex(bytes);
  // Weights first, the manifest that names them last: a crash leaves the previous model loadable.
  WriteFileAtomically(dir / manifest.weights_file, bytes);
  WriteFileAtomically(dir / kRuntimeManifestName, ToJson(manifest).dump(2) + "\n");
  static const std::regex kWeightsPattern(R"(weights-\d+\.bin)");
  for (const auto& entry : fs::directory_iterator(dir)) {
    const auto name = entry.path().filename().string();
    if (name != manifest.weights_file && std::regex_match(name, kWeightsPattern)) fs::remove(entry.path());
  }
}

}  // namespace terrafe::models
