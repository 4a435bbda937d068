#pragma once
// Validation of options structs, in the Ceres style: every failing field is
// reported with its value and the rule it breaks, e.g.
//   "VehicleParams.mass = -1: must be > 0".
//
//   OptionsChecker check("VehicleParams");
//   check.Require(mass > 0, "mass", mass, "must be > 0");
//   return check.Finish(error);   // bool IsValid(std::string* error) const

#include <sstream>
#include <string>
#include <string_view>
#include <vector>

#include "terrafe/core/error.h"

namespace terrafe {

class OptionsChecker {
 public:
  explicit OptionsChecker(std::string_view struct_name) : struct_name_(struct_name) {}

  template <typename T>
  void Require(bool ok, std::string_view field, const T& value, std::string_view rule) {
    if (ok) return;
    std::ostringstream out;
    out << struct_name_ << "." << field << " = " << value << ": " << rule;
    failures_.push_back(out.str());
  }

  bool ok() const { return failures_.empty(); }
  const std::vector<std::string>& failures() const { return failures_; }
  // All failures joined with "; ".
  std::string Message() const;
  // Writes the message to *error (if not null) and returns ok().
  bool Finish(std::string* error) const;
  // Throws OptionsError with the message when not ok().
  void ThrowIfInvalid() const;

 private:
  std::string struct_name_;
  std::vector<std::string> failures_;
};

// Throws OptionsError when options.IsValid(&error) is false.
template <typename Options>
void Validate(const Options& options) {
  std::string error;
  if (!options.IsValid(&error)) throw OptionsError(error);
}

}  // namespace terrafe
