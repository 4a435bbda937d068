// Writes the seed corpus of fuzz_checkpoint_pt: the weights of a seeded network of the
// harness's architecture (checkpoint_pt_harness.h) as SaveCheckpoint writes them, and
// crafted variants that an attacker could write (each with a valid zip; the harness
// does not check the manifest's hash):
//   valid             the weights as written
//   small_record      weight_1's storage pointed at the smallest record (a bias's): the
//                     pickle still claims 768 floats, the record holds 48
//   strides           weight_0's first stride 2^24: far past its 384-float storage
//   missing_record    weight_1's storage pointed at a record that does not exist
// Usage (in the fuzz build): cmake --build build-fuzz --target make_checkpoint_pt_seeds &&
//   build-fuzz/fuzz/make_checkpoint_pt_seeds fuzz/corpus/checkpoint_pt

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include <caffe2/serialize/inline_container.h>

#include "../checkpoint_pt_harness.h"
#include "terrafe/core/file_io.h"
#include "torch_networks.h"

namespace fs = std::filesystem;
using namespace terrafe;

namespace {

std::string Binunicode(const std::string& text) {
  std::string op = "X" + std::string(4, '\0') + text;
  const auto size = static_cast<std::uint32_t>(text.size());
  std::memcpy(op.data() + 1, &size, 4);
  return op;
}

using Records = std::vector<std::pair<std::string, std::string>>;

Records Read(const fs::path& path) {
  Records records;
  caffe2::serialize::PyTorchStreamReader reader(path.string());
  for (const auto& name : reader.getAllRecords()) {
    auto [data, size] = reader.getRecord(name);
    records.emplace_back(name, std::string(static_cast<const char*>(data.get()), size));
  }
  return records;
}

void Write(const fs::path& path, const Records& records) {
  caffe2::serialize::PyTorchStreamWriter writer(path.string());
  for (const auto& [name, bytes] : records) writer.writeRecord(name, bytes.data(), bytes.size());
  writer.writeEndOfFile();
}

std::string& Pickle(Records& records) {
  for (auto& [name, bytes] : records) {
    if (name == "data.pkl") return bytes;
  }
  throw std::runtime_error("no data.pkl");
}

// The storage key written first after parameter `name`'s own name: its storage.
std::size_t KeyAfter(const std::string& pickle, const std::string& name, const Records& records, std::string* key) {
  const std::size_t after = pickle.find(Binunicode(name));
  std::size_t best = std::string::npos;
  for (const auto& [record, bytes] : records) {
    if (record.rfind("data/", 0) != 0) continue;
    const std::size_t at = pickle.find(Binunicode(record.substr(5)), after);
    if (at < best) best = at, *key = record.substr(5);
  }
  if (after == std::string::npos || best == std::string::npos) throw std::runtime_error("no storage key for " + name);
  return best;
}

void Variant(const Records& valid, const fs::path& out, const std::function<void(Records&)>& craft) {
  Records records = valid;
  craft(records);
  Write(out, records);
  std::printf("wrote %s\n", out.c_str());
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: make_checkpoint_pt_seeds CORPUS_DIR\n");
    return 2;
  }
  const fs::path corpus = argv[1];
  fs::create_directories(corpus);
  const fs::path scratch = fs::temp_directory_path() / "terrafe-make-checkpoint-pt-seeds";
  fs::remove_all(scratch);
  torch::manual_seed(7);
  const models::CheckpointManifest manifest = fuzz::PtHarnessManifest();
  models::torch_impl::SaveCheckpoint(scratch, models::torch_impl::BasisNetwork(manifest.model), manifest);
  const Records valid = Read(scratch / manifest.weights_file);
  Variant(valid, corpus / "valid", [](Records&) {});
  Variant(valid, corpus / "small_record", [](Records& records) {
    std::string small;
    std::size_t small_size = 0;
    for (const auto& [name, bytes] : records) {
      if (name.rfind("data/", 0) == 0 && (small.empty() || bytes.size() < small_size)) {
        small = name.substr(5), small_size = bytes.size();
      }
    }
    std::string& pickle = Pickle(records);
    std::string key;
    const std::size_t at = KeyAfter(pickle, "weight_1", records, &key);
    pickle.replace(at, Binunicode(key).size(), Binunicode(small));
  });
  Variant(valid, corpus / "strides", [](Records& records) {
    std::string& pickle = Pickle(records);
    const std::string contiguous("(K\x80K\x10K\x01t", 8);  // weight_0 [3, 8, 16]: strides (128, 16, 1)
    const std::size_t at = pickle.find(contiguous);
    if (at == std::string::npos) throw std::runtime_error("stride tuple not found");
    pickle.replace(at, contiguous.size(), std::string("(J\x00\x00\x00\x01K\x10K\x01t", 11));
  });
  Variant(valid, corpus / "missing_record", [](Records& records) {
    std::string& pickle = Pickle(records);
    std::string key;
    const std::size_t at = KeyAfter(pickle, "weight_1", records, &key);
    pickle.replace(at, Binunicode(key).size(), Binunicode("999"));
  });
  fs::remove_all(scratch);
  return 0;
}
