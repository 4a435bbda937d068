#pragma once
// Strict reading of YAML configuration files (yaml-cpp). YAML itself allows what a
// configuration should not: a key given twice in one mapping (yaml-cpp keeps both and a
// lookup finds the first, so the second is silently ignored), a second document after
// `---` (ignored by YAML::Load), explicit tags (`!!str 16` still reads as the integer 16)
// and aliases (`*name`, which let a small file name one node many times). These are
// refused here, with the file, the line and the key path ("kinds.train.cpus").
//
// The callers include <yaml-cpp/yaml.h> themselves; this header only names YAML::Node.

#include <filesystem>
#include <string>

namespace YAML {
class Node;
}  // namespace YAML

namespace terrafe {

// Parses `text` (from `source`, named in messages) as exactly one YAML document (or
// none: a null node) with no duplicate keys, no explicit tags, no aliases and mapping keys
// that are scalars. Throws InputError(source, line, key path, reason), also for syntax
// errors.
YAML::Node ParseYamlStrictly(const std::string& text, const std::string& source);

// ParseYamlStrictly on the content of `file`; IoError when it cannot be read.
YAML::Node LoadYamlFileStrictly(const std::filesystem::path& file);

// True for a quoted scalar ("16", '16'): YAML makes it a string, so it must not be read
// as a number or a boolean.
bool IsQuotedYamlScalar(const YAML::Node& node);

}  // namespace terrafe
