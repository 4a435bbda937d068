#include "terrafe/core/error.h"

#include <utility>

namespace terrafe {
namespace {

std::string FormatInputError(const std::string& file, std::size_t line, const std::string& field,
                             const std::string& reason) {
  std::string message = file;
  if (line > 0) message.append(":").append(std::to_string(line));
  if (!field.empty()) message.append(": field '").append(field).append("'");
  message.append(": ").append(reason);
  return message;
}

}  // namespace

InputError::InputError(std::string file, std::size_t line, std::string field, std::string reason)
    : Error(FormatInputError(file, line, field, reason)),
      file_(std::move(file)),
      line_(line),
      field_(std::move(field)),
      reason_(std::move(reason)) {}

}  // namespace terrafe
