#include "terrafe/core/options.h"

namespace terrafe {

std::string OptionsChecker::Message() const {
  std::string message;
  for (const auto& failure : failures_) {
    if (!message.empty()) message += "; ";
    message += failure;
  }
  return message;
}

bool OptionsChecker::Finish(std::string* error) const {
  if (error != nullptr) *error = Message();
  return ok();
}

void OptionsChecker::ThrowIfInvalid() const {
  if (!ok()) throw OptionsError(Message());
}

}  // namespace terrafe
