#pragma once
// Error types. terrafe throws on bad user input (files, options, checkpoints) with a
// message that names what is wrong; invariants inside the library are asserted.

#include <cstddef>
#include <stdexcept>
#include <string>

namespace terrafe {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Bad content in an input file: names the file, the 1-based line (0 if not
// applicable), the field (may be empty) and the reason.
class InputError : public Error {
 public:
  InputError(std::string file, std::size_t line, std::string field, std::string reason);

  const std::string& file() const { return file_; }
  std::size_t line() const { return line_; }
  const std::string& field() const { return field_; }
  const std::string& reason() const { return reason_; }

 private:
  std::string file_;
  std::size_t line_;
  std::string field_;
  std::string reason_;
};

// An options struct failed validation; the message lists every failing field.
class OptionsError : public Error {
 public:
  using Error::Error;
};

// A file could not be opened, read or written.
class IoError : public Error {
 public:
  using Error::Error;
};

}  // namespace terrafe
