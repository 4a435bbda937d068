#include "terrafe/models/checkpoint.h"

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <fstream>

#include "terrafe/core/file_io.h"
#include "terrafe/core/hash.h"
#include "terrafe/models/function_encoder.h"

namespace terrafe::models {
namespace fs = std::filesystem;
namespace {
// A manifest is a few kB; larger files (or special files) are refused unread.
constexpr std::uintmax_t kMaxManifestBytes = 1 << 20;
}  // namespace

std::string HashBytes(const void* data, std::size_t size, std::uint64_t seed) {
  return HexDigest(Fnv1a64(std::string_view(static_cast<const char*>(data), size), seed));
}

std::string WeightsHash(const fs::path& path) { return "sha256:" + Sha256HexOfFile(path); }

std::string DefinitionHash(const nlohmann::json& definition) { return Sha256Hex(definition.dump()); }

fs::path ResolveCheckpointDir(const fs::path& path) {
  if (path.filename() == "manifest.json" && fs::is_regular_file(path)) {
    return path.parent_path().empty() ? fs::path(".") : path.parent_path();
  }
  if (fs::exists(path / "manifest.json")) return path;
  if (fs::exists(path / "checkpoint" / "manifest.json")) return path / "checkpoint";
  throw CheckpointError(path.string() + ": not a checkpoint (no manifest.json in it or in checkpoint/)");
}

nlohmann::json ToJson(const CheckpointManifest& manifest) {
  nlohmann::json json{{"format", kCheckpointFormatName},
                      {"format_version", manifest.format_version},
                      {"model", manifest.model},
                      {"step", manifest.step},
                      {"training", manifest.training},
                      {"data_fingerprint", manifest.data_fingerprint},
                      {"metrics", manifest.metrics},
                      {"weights_file", manifest.weights_file},
                      {"weights_hash", manifest.weights_hash},
                      {"resume", manifest.resume}};
  if (manifest.format_version >= 2) json["definition_sha256"] = DefinitionHash(json["model"]);
  return json;
}

CheckpointManifest ManifestFromJson(const nlohmann::json& json, const std::string& source) {
  auto fail = [&](const std::string& what) { return CheckpointError(source + ": " + what); };
  if (!json.is_object()) throw fail("not a JSON object");
  const auto format = json.find("format");
  if (format == json.end() || !format->is_string() || format->get<std::string>() != kCheckpointFormatName) {
    throw fail("not a terrafe checkpoint (field 'format' is not '" + std::string(kCheckpointFormatName) + "')");
  }
  // Integers are range-checked as JSON numbers: 1e300 must not reach a float-to-int conversion.
  auto integer = [&](const char* field) {
    const auto& value = json.at(field);
    if (!value.is_number_integer() || (!value.is_number_unsigned() && value.get<std::int64_t>() < 0) ||
        (value.is_number_unsigned() && value.get<std::uint64_t>() > (1ULL << 40))) {
      throw fail(std::string("field '") + field + "' = " + value.dump() + ": must be an integer in [0, 2^40]");
    }
    return value.get<long>();
  };
  CheckpointManifest manifest;
  try {
    manifest.format_version = static_cast<int>(std::min(integer("format_version"), 1L << 20));
    if (manifest.format_version < 1 || manifest.format_version > kCheckpointFormatVersion) {
      throw fail("format version " + std::to_string(manifest.format_version) +
                 " is not supported (this build reads 1 to " + std::to_string(kCheckpointFormatVersion) + ")");
    }
    manifest.model = json.at("model").get<ModelConfig>();
    manifest.step = integer("step");
    manifest.training = json.value("training", nlohmann::json::object());
    manifest.data_fingerprint = json.value("data_fingerprint", std::string());
    manifest.metrics = json.value("metrics", nlohmann::json::object());
    manifest.weights_file = json.at("weights_file").get<std::string>();
    manifest.weights_hash = json.at("weights_hash").get<std::string>();
    manifest.resume = json.value("resume", nlohmann::json::object());
  } catch (const CheckpointError&) {
    throw;
  } catch (const std::exception& e) {
    throw fail(std::string("bad manifest: ") + e.what());
  }
  std::string error;
  if (!manifest.model.IsValid(&error)) throw fail("invalid model config: " + error);
  if (manifest.weights_file.empty() || manifest.weights_file.find('/') != std::string::npos) {
    throw fail("field 'weights_file' must be a plain file name");
  }
  // Version 2: the model definition is what was written with the weights.
  if (manifest.format_version >= 2) {
    const auto recorded = json.find("definition_sha256");
    if (recorded == json.end() || !recorded->is_string()) {
      throw fail("field 'definition_sha256' is missing (format version " + std::to_string(manifest.format_version) +
                 " records the hash of 'model')");
    }
    const std::string hash = DefinitionHash(json.at("model"));
    if (recorded->get<std::string>() != hash) {
      throw fail("field 'model' was edited after the checkpoint was written (its SHA-256 is " + hash +
                 ", 'definition_sha256' says " + recorded->get<std::string>() + ")");
    }
  }
  return manifest;
}

CheckpointManifest ReadManifest(const fs::path& dir) {
  const fs::path path = dir / "manifest.json";
  if (!fs::exists(path)) throw CheckpointError(dir.string() + ": not a checkpoint (no manifest.json)");
  // A manifest is a few kB: refuse special files and absurd sizes before reading.
  if (!fs::is_regular_file(path) || fs::file_size(path) > kMaxManifestBytes) {
    throw CheckpointError(path.string() + ": must be a regular file of at most " + std::to_string(kMaxManifestBytes) +
                          " bytes");
  }
  nlohmann::json json;
  try {
    json = nlohmann::json::parse(ReadFile(path));
  } catch (const nlohmann::json::exception& e) {
    throw CheckpointError(path.string() + ": malformed JSON: " + e.what());
  }
  CheckpointManifest manifest = ManifestFromJson(json, path.string());
  const fs::path weights = dir / manifest.weights_file;
  const auto status = fs::symlink_status(weights);
  if (!fs::exists(status)) throw CheckpointError(weights.string() + ": weights file named by the manifest is missing");
  if (!fs::is_regular_file(status)) {
    throw CheckpointError(weights.string() + ": weights file must be a regular file (not a symlink, FIFO or device)");
  }
  // Legacy manifests (before SHA-256) hold a bare FNV-1a hash: verified as such.
  const bool legacy = manifest.weights_hash.rfind("sha256:", 0) != 0;
  const std::string content = legacy ? ReadFile(weights) : std::string();
  const std::string hash = legacy ? HashBytes(content.data(), content.size()) : WeightsHash(weights);
  if (hash != manifest.weights_hash) {
    throw CheckpointError(weights.string() + ": corrupted or tampered with (hash " + hash + ", manifest says " +
                          manifest.weights_hash + ")");
  }
  return manifest;
}

void CheckCompatible(const CheckpointManifest& manifest, const ModelConfig& expected) {
  const ModelConfig& got = manifest.model;
  std::string differences;
  auto note = [&](const std::string& field, const std::string& a, const std::string& b) {
    if (a == b) return;
    if (!differences.empty()) differences += "; ";
    differences += field + ": checkpoint " + a + ", expected " + b;
  };
  auto widths = [](const std::vector<int>& h) {
    std::string s = "[";
    for (std::size_t i = 0; i < h.size(); ++i) s += (i ? "," : "") + std::to_string(h[i]);
    return s + "]";
  };
  note("kind", ModelName(got), ModelName(expected));
  note("k", std::to_string(got.num_bases), std::to_string(expected.num_bases));
  note("hidden", widths(got.hidden), widths(expected.hidden));
  note("activation", ToString(got.activation), ToString(expected.activation));
  note("integrator", ToString(got.integrator), ToString(expected.integrator));
  if (!differences.empty()) throw CheckpointError("checkpoint does not match the configuration: " + differences);
}

std::unique_ptr<DynamicsModel> MakeDynamicsModel(const LoadedModel& loaded) {
  if (loaded.manifest.model.kind == ModelKind::kNeuralOde) return std::make_unique<NeuralOde>(loaded.bases);
  return std::make_unique<FunctionEncoder>(loaded.bases);
}

}  // namespace terrafe::models
