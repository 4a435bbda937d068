// The LibTorch side of the learned models (training only; the runtime never links it).
#include "torch_networks.h"

#include <cmath>
#include <limits>
#include <map>
#include <memory>
#include <regex>
#include <set>
#include <sstream>

#include <caffe2/serialize/inline_container.h>
#include <torch/csrc/jit/serialization/import_read.h>
#include <torch/csrc/jit/serialization/storage_context.h>
#include <torch/csrc/jit/serialization/unpickler.h>

#include "terrafe/train/checkpoint_io.h"

#include "terrafe/core/file_io.h"
#include "terrafe/core/options.h"

namespace terrafe::models::torch_impl {
namespace fs = std::filesystem;

namespace {

torch::Tensor Activate(const torch::Tensor& x, Activation activation) {
  switch (activation) {
    case Activation::kRelu: return torch::relu(x);
    case Activation::kTanh: return torch::tanh(x);
    case Activation::kSilu: return x * torch::sigmoid(x);
  }
  return x;
}

std::vector<int> LayerWidths(const ModelConfig& config) {
  std::vector<int> widths{ModelConfig::kInputDim};
  widths.insert(widths.end(), config.hidden.begin(), config.hidden.end());
  widths.push_back(ModelConfig::kOutputDim);
  return widths;
}

}  // namespace

BasisNetworkImpl::BasisNetworkImpl(const ModelConfig& config) : config_(config) {
  Validate(config_);
  const auto widths = LayerWidths(config_);
  const int k = config_.NumNetworks();
  for (std::size_t l = 0; l + 1 < widths.size(); ++l) {
    // nn.Linear's default initialisation, U(-1/sqrt(in), 1/sqrt(in)), for each basis.
    const double bound = 1.0 / std::sqrt(static_cast<double>(widths[l]));
    auto w = torch::empty({k, widths[l], widths[l + 1]}).uniform_(-bound, bound);
    auto b = torch::empty({k, 1, widths[l + 1]}).uniform_(-bound, bound);
    weights.push_back(register_parameter("weight_" + std::to_string(l), w));
    biases.push_back(register_parameter("bias_" + std::to_string(l), b));
  }
}

torch::Tensor BasisNetworkImpl::VectorField(const torch::Tensor& input) const {
  torch::Tensor h = input;
  for (std::size_t l = 0; l < weights.size(); ++l) {
    if (bf16_matmuls_) {
      h = torch::baddbmm(biases[l].to(torch::kBFloat16), h.to(torch::kBFloat16), weights[l].to(torch::kBFloat16))
              .to(torch::kFloat32);
    } else {
      h = torch::baddbmm(biases[l], h, weights[l]);
    }
    if (l + 1 < weights.size()) h = Activate(h, config_.activation);
  }
  return h;
}

torch::Tensor BasisNetworkImpl::Increments(const torch::Tensor& s, const torch::Tensor& u,
                                           const torch::Tensor& dt) const {
  const auto n = s.size(0);
  const auto k = static_cast<long>(config_.NumNetworks());
  // Pose invariance: the networks see [0, 0, 0, vx, vy, wz].
  const auto s0 = torch::cat({torch::zeros({n, 3}, s.options()), s.slice(1, 3, 6)}, 1);
  const auto x0 = s0.unsqueeze(0).expand({k, n, kStateDim});
  const auto uk = u.unsqueeze(0).expand({k, n, kCommandDim});
  const auto step = dt.reshape({1, n, 1});
  auto field = [&](const torch::Tensor& x) { return VectorField(torch::cat({x, uk}, 2)); };
  if (config_.integrator == Integrator::kEuler) return step * field(x0);
  const auto k1 = field(x0);
  const auto k2 = field(x0 + 0.5 * step * k1);
  const auto k3 = field(x0 + 0.5 * step * k2);
  const auto k4 = field(x0 + step * k3);
  return step / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
}

SplitIncrements SplitResidual(const torch::Tensor& g, const ModelConfig& config) {
  if (!config.residual) return {g, torch::Tensor()};
  return {g.slice(0, 0, config.num_bases), g[config.num_bases]};
}

torch::Tensor FitTargets(const torch::Tensor& dx, const torch::Tensor& residual) {
  return residual.defined() ? dx - residual : dx;
}

torch::Tensor FitCoefficients(const torch::Tensor& g, const torch::Tensor& dx, double lambda) {
  const auto k = g.size(0), b = g.size(1), n = g.size(2);
  // Each basis' outputs over the n points and 6 components form one column.
  const auto a = g.permute({1, 2, 3, 0}).reshape({b, n * kStateDim, k});
  const auto y = dx.reshape({b, n * kStateDim, 1});
  const auto at = a.transpose(1, 2);
  const auto gram = torch::bmm(at, a) / static_cast<double>(n);
  const auto rhs = torch::bmm(at, y) / static_cast<double>(n);
  const auto eye = torch::eye(k, g.options()).unsqueeze(0);
  return torch::linalg::solve(gram + lambda * eye, rhs, /*left=*/true).squeeze(2);
}

torch::Tensor CombineBases(const torch::Tensor& alpha, const torch::Tensor& g) {
  // [B, k] x [k, B, m, 6] -> [B, m, 6]
  return torch::einsum("bk,kbmd->bmd", {alpha, g});
}

BasisSet Export(const BasisNetwork& network) {
  torch::NoGradGuard no_grad;
  const auto& config = network->config();
  std::vector<MlpWeights> bases(static_cast<std::size_t>(config.NumNetworks()));  // FE + Res: the residual last
  for (int j = 0; j < config.NumNetworks(); ++j) {
    bases[static_cast<std::size_t>(j)].activation = config.activation;
    for (std::size_t l = 0; l < network->weights.size(); ++l) {
      // torch stores [in, out] for x @ W; the exported layer is [out, in].
      const auto w = network->weights[l][j].t().contiguous().to(torch::kFloat32);
      const auto b = network->biases[l][j][0].contiguous().to(torch::kFloat32);
      DenseLayer layer;
      layer.weight = Eigen::Map<const RowMatrixXf>(w.data_ptr<float>(), w.size(0), w.size(1));
      layer.bias = Eigen::Map<const Eigen::VectorXf>(b.data_ptr<float>(), b.size(0));
      bases[static_cast<std::size_t>(j)].layers.push_back(std::move(layer));
    }
  }
  return BasisSet(config, std::move(bases));
}

void Import(const BasisSet& bases, BasisNetwork& network) {
  torch::NoGradGuard no_grad;
  if (!(bases.config() == network->config())) throw std::invalid_argument("Import: configurations differ");
  for (int j = 0; j < bases.config().NumNetworks(); ++j) {
    const auto& mlp = j < bases.num_bases() ? bases.bases()[static_cast<std::size_t>(j)] : bases.residual();
    for (std::size_t l = 0; l < network->weights.size(); ++l) {
      const auto& layer = mlp.layers[l];
      auto w = torch::from_blob(const_cast<float*>(layer.weight.data()), {layer.weight.rows(), layer.weight.cols()});
      auto b = torch::from_blob(const_cast<float*>(layer.bias.data()), {layer.bias.size()});
      network->weights[l][j].copy_(w.t());
      network->biases[l][j][0].copy_(b);
    }
  }
}

void SaveCheckpoint(const fs::path& dir, const BasisNetwork& network, CheckpointManifest manifest) {
  fs::create_directories(dir);
  const std::string weights_name = "weights-" + std::to_string(manifest.step) + ".pt";
  {
    torch::serialize::OutputArchive archive;
    const auto params = network->named_parameters();
    for (const auto& item : params) archive.write(item.key(), item.value().detach());
    // In memory, then one checked atomic write: LibTorch's file writer ends in std::terminate on a full disk.
    std::ostringstream bytes;
    archive.save_to(bytes);
    WriteFileAtomically(dir / weights_name, bytes.str());
  }
  manifest.format_version = kCheckpointFormatVersion;  // also when it resumes a version 1 checkpoint
  manifest.weights_file = weights_name;
  manifest.weights_hash = WeightsHash(dir / weights_name);
  manifest.model = network->config();
  WriteFileAtomically(dir / "manifest.json", ToJson(manifest).dump(2) + "\n");
  // The new manifest is in place: older weights are no longer referenced.
  static const std::regex kWeightsPattern(R"(weights-\d+\.pt(\.partial|\.tmp\.\d+\.\d+)?)");
  for (const auto& entry : fs::directory_iterator(dir)) {
    const auto name = entry.path().filename().string();
    if (name != weights_name && std::regex_match(name, kWeightsPattern)) fs::remove(entry.path());
  }
}

namespace {

// The elements a tensor's sizes and strides reach, past its storage offset, must lie
// inside its storage; the unpickler does not check this, so a crafted file could make
// copy_ read past the heap buffer.
void CheckStorageBounds(const torch::Tensor& value, const std::string& where) {
  if (!value.has_storage()) throw CheckpointError(where + ": has no storage");
  if (value.numel() == 0) return;
  long long last = value.storage_offset();
  if (last < 0) throw CheckpointError(where + ": negative storage offset " + std::to_string(last));
  for (long d = 0; d < value.dim(); ++d) {
    const long long stride = value.stride(d);
    if (stride < 0) throw CheckpointError(where + ": negative stride " + std::to_string(stride));
    const long long size = value.size(d);
    // Overflow-safe: the storage bytes bound any reachable offset.
    if (stride > 0 && size - 1 > (std::numeric_limits<long long>::max() - last) / stride) {
      throw CheckpointError(where + ": sizes and strides overflow");
    }
    last += (size - 1) * stride;
  }
  const auto item = static_cast<long long>(value.element_size());
  const auto storage_bytes = static_cast<long long>(value.storage().nbytes());
  if ((last + 1) > storage_bytes / item) {
    throw CheckpointError(where + ": sizes " + c10::str(value.sizes()) + " and strides " + c10::str(value.strides()) +
                          " (offset " + std::to_string(value.storage_offset()) + ") reach element " +
                          std::to_string(last) + " of a storage holding " + std::to_string(storage_bytes / item) +
                          " (its record in the file has " + std::to_string(storage_bytes) + " bytes)");
  }
}

// Names the first non-finite value of parameter `key` (weight_l [k, in, out] or
// bias_l [k, 1, out]) by layer, basis and index.
void CheckFinite(const torch::Tensor& value, const std::string& key, const std::string& where) {
  const auto finite = torch::isfinite(value);
  if (finite.all().item<bool>()) return;
  const auto first = torch::nonzero(finite.logical_not())[0];
  const long basis = first[0].item<long>();
  const long row = first[1].item<long>();
  const long col = first[2].item<long>();
  const bool is_weight = key.rfind("weight_", 0) == 0;
  const std::string layer = key.substr(key.find('_') + 1);
  const std::string index = is_weight ? "weight[out " + std::to_string(col) + "][in " + std::to_string(row) + "]"
                                      : "bias[" + std::to_string(col) + "]";
  throw CheckpointError(where + ": parameter '" + key + "' has a non-finite value " +
                        std::to_string(value.index({basis, row, col}).item<double>()) + " at layer " + layer +
                        ", basis " + std::to_string(basis) + ", " + index);
}

// The tensors of a weights file, by name. The file is the archive that
// torch::serialize::OutputArchive writes: a zip of data.pkl (the pickled module: a dict of
// its tensors) and data/<key>, one record per storage. LibTorch's own reader sizes each
// storage from the element count the pickle claims, not from the record's bytes, so a
// pickle that points a large tensor at a small record makes every later read of the
// tensor run past the record's buffer. Here every storage is made first from its record,
// with the record's real size, and the unpickler takes its storages from those (it reads
// no record itself); CheckStorageBounds then checks sizes and strides against the bytes
// that are really there. A tensor whose storage is not one of these is refused.
std::map<std::string, torch::Tensor> ReadArchiveTensors(const fs::path& path) {
  caffe2::serialize::PyTorchStreamReader reader(path.string());
  auto storages = std::make_shared<torch::jit::DeserializationStorageContext>();
  std::set<const c10::StorageImpl*> from_records;
  const std::string prefix = "data/";
  for (const auto& name : reader.getAllRecords()) {
    if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) continue;
    auto [data, bytes] = reader.getRecord(name);
    c10::Storage storage(c10::Storage::use_byte_size_t(), bytes, std::move(data), /*allocator=*/nullptr,
                         /*resizable=*/false);
    from_records.insert(storage.unsafeGetStorageImpl());
    storages->addStorage(name.substr(prefix.size()), std::move(storage));
  }
  // Any class the pickle names is an empty class here: its objects are kept as the
  // dictionaries of their attributes (no code from the file is compiled or run).
  auto unit = std::make_shared<torch::jit::CompilationUnit>();
  const torch::jit::TypeResolver resolve = [unit](const c10::QualifiedName& name) {
    c10::ClassTypePtr type = unit->get_class(name);
    if (!type) {
      type = c10::ClassType::create(name, unit);
      unit->register_type(type);
    }
    return c10::StrongTypePtr(unit, type);
  };
  std::map<const c10::ivalue::Object*, c10::impl::GenericDict> states;
  const torch::jit::ObjLoader load_object = [&states](const c10::StrongTypePtr& type, c10::IValue state) {
    if (!state.isGenericDict()) throw CheckpointError("an object's state is not a dictionary of attributes");
    auto object = c10::ivalue::Object::create(type, 0);
    states.emplace(object.get(), state.toGenericDict());
    return object;
  };
  const c10::IValue module = torch::jit::readArchiveAndTensors("data", /*pickle_prefix=*/"", /*tensor_prefix=*/"",
                                                               resolve, load_object, c10::Device(c10::kCPU), reader,
                                                               torch::jit::Unpickler::defaultTypeParser, storages);
  if (!module.isObject() || !states.count(module.toObject().get())) {
    throw CheckpointError("data.pkl does not hold a module");
  }
  std::map<std::string, torch::Tensor> tensors;
  for (const auto& entry : states.at(module.toObject().get())) {
    if (!entry.key().isString() || !entry.value().isTensor()) continue;
    const torch::Tensor tensor = entry.value().toTensor();
    if (tensor.has_storage() && tensor.numel() > 0 && !from_records.count(tensor.storage().unsafeGetStorageImpl())) {
      throw CheckpointError("tensor '" + entry.key().toStringRef() +
                            "' has a storage that is not a record of the file");
    }
    tensors.emplace(entry.key().toStringRef(), tensor);
  }
  return tensors;
}

}  // namespace

BasisNetwork LoadNetwork(const fs::path& dir, const CheckpointManifest& manifest) {
  BasisNetwork network(manifest.model);
  const fs::path path = dir / manifest.weights_file;
  std::map<std::string, torch::Tensor> tensors;
  try {
    tensors = ReadArchiveTensors(path);
  } catch (const CheckpointError& e) {
    throw CheckpointError(path.string() + ": " + e.what());
  } catch (const std::exception& e) {
    throw CheckpointError(path.string() + ": cannot read LibTorch weights: " + std::string(e.what()).substr(0, 200));
  }
  torch::NoGradGuard no_grad;
  for (auto& item : network->named_parameters()) {
    const auto found = tensors.find(item.key());
    if (found == tensors.end()) throw CheckpointError(path.string() + ": parameter '" + item.key() + "' is missing");
    const torch::Tensor& value = found->second;
    const std::string where = path.string() + ": parameter '" + item.key() + "'";
    if (!value.defined()) throw CheckpointError(where + " is not a tensor");
    if (value.sizes() != item.value().sizes()) {
      throw CheckpointError(where + " has shape " + c10::str(value.sizes()) + ", the manifest implies " +
                            c10::str(item.value().sizes()));
    }
    if (value.scalar_type() != torch::kFloat32 || value.layout() != torch::kStrided || !value.device().is_cpu()) {
      throw CheckpointError(where + " must be a dense CPU float32 tensor, is " + c10::str(value.scalar_type()) + " " +
                            c10::str(value.layout()) + " on " + value.device().str());
    }
    CheckStorageBounds(value, where);
    CheckFinite(value, item.key(), path.string());
    item.value().copy_(value);
  }
  return network;
}

}  // namespace terrafe::models::torch_impl

namespace terrafe::train {

models::LoadedModel LoadCheckpoint(const std::filesystem::path& path) {
  const auto dir = models::ResolveCheckpointDir(path);
  models::CheckpointManifest manifest = models::ReadManifest(dir);
  const auto network = models::torch_impl::LoadNetwork(dir, manifest);
  return models::LoadedModel{std::move(manifest), models::torch_impl::Export(network)};
}

}  // namespace terrafe::train
