#include <iostream>
#include <memory>

#include "commands.h"
#include "terrafe/experiments/training.h"
#include "terrafe/models/runtime_model.h"

namespace terrafe::cli {

void RegisterExport(CLI::App& app) {
  auto model = std::make_shared<std::string>();
  auto quiet = std::make_shared<bool>(false);
  auto* cmd = app.add_subcommand("export",
                                 "Write the LibTorch-free runtime model (model.json + weights-<step>.bin, "
                                 "with the prior of the training scenes) of a checkpoint trained before "
                                 "training wrote one");
  cmd->add_option("model", *model, "Run folder or checkpoint folder")->required()->check(CLI::ExistingDirectory);
  cmd->add_flag("-q,--quiet", *quiet, "Print nothing on success");
  cmd->callback([model, quiet] {
    const auto dir = experiments::ExportRuntimeModel(*model);
    const auto loaded = models::LoadModel(dir);
    if (!*quiet) {
      std::cout << "wrote " << (dir / models::kRuntimeManifestName).string() << " (step " << loaded.manifest.step
                << ", k = " << loaded.bases.num_bases() << ", prior over " << loaded.manifest.prior.scenes.size()
                << " scenes)\n";
    }
  });
}

}  // namespace terrafe::cli
