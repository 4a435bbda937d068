#include "terrafe/core/yaml.h"

#include <sstream>
#include <vector>

#include <yaml-cpp/eventhandler.h>
#include <yaml-cpp/yaml.h>

#include "terrafe/core/error.h"
#include "terrafe/core/file_io.h"

namespace terrafe {
namespace {

// Deeper nesting than any configuration needs; bounds the checker's own stack too.
constexpr std::size_t kMaxDepth = 64;

// Walks the parser's events once (no node is built twice) and throws on the first thing
// a configuration must not hold.
class StrictChecker : public YAML::EventHandler {
 public:
  explicit StrictChecker(const std::string& source) : source_(source) {}

  int documents = 0;

  void OnDocumentStart(const YAML::Mark& mark) override {
    if (++documents > 1) Fail(mark, "", "a second YAML document (after '---'): a configuration file holds one");
  }
  void OnDocumentEnd() override {}
  void OnNull(const YAML::Mark& mark, YAML::anchor_t) override { Value(mark, ""); }
  void OnAlias(const YAML::Mark& mark, YAML::anchor_t) override {
    Fail(mark, Path(), "aliases (*name) are not supported: write the value out");
  }
  void OnScalar(const YAML::Mark& mark, const std::string& tag, YAML::anchor_t, const std::string& value) override {
    CheckTag(mark, tag);
    Value(mark, value);
  }
  void OnSequenceStart(const YAML::Mark& mark, const std::string& tag, YAML::anchor_t,
                       YAML::EmitterStyle::value) override {
    CheckTag(mark, tag);
    Open(mark, /*is_map=*/false);
  }
  void OnSequenceEnd() override { Close(); }
  void OnMapStart(const YAML::Mark& mark, const std::string& tag, YAML::anchor_t, YAML::EmitterStyle::value) override {
    CheckTag(mark, tag);
    Open(mark, /*is_map=*/true);
  }
  void OnMapEnd() override { Close(); }

 private:
  struct Frame {
    bool is_map = false;
    bool expecting_key = true;                      // maps: the next node is a key
    std::string key;                                // maps: the key of the value being read
    std::vector<std::pair<std::string, int>> keys;  // maps: every key so far and its line
  };

  [[noreturn]] void Fail(const YAML::Mark& mark, const std::string& key, const std::string& reason) const {
    throw InputError(source_, static_cast<std::size_t>(mark.line + 1), key, reason);
  }

  std::string Path() const {
    std::string path;
    for (const auto& frame : stack_) {
      if (!frame.is_map || frame.expecting_key) continue;
      path += (path.empty() ? "" : ".") + frame.key;
    }
    return path;
  }

  // Plain scalars carry the tag "?", quoted ones "!"; anything else was written out.
  void CheckTag(const YAML::Mark& mark, const std::string& tag) const {
    if (tag == "?" || tag == "!" || tag.empty()) return;
    std::string shown = tag;
    const std::string core = "tag:yaml.org,2002:";
    if (shown.rfind(core, 0) == 0) shown = "!!" + shown.substr(core.size());
    Fail(mark, Path(), "explicit YAML tags (" + shown + ") are not supported: write the plain value");
  }

  // A scalar or null: a key of the enclosing map, or a value.
  void Value(const YAML::Mark& mark, const std::string& text) {
    if (stack_.empty() || !stack_.back().is_map) return;
    Frame& frame = stack_.back();
    if (!frame.expecting_key) {
      frame.expecting_key = true;
      return;
    }
    for (const auto& [key, line] : frame.keys) {
      if (key == text) {
        frame.key = text;
        frame.expecting_key = false;
        Fail(mark, Path(), "duplicate key (first given on line " + std::to_string(line) + ")");
      }
    }
    frame.keys.emplace_back(text, mark.line + 1);
    frame.key = text;
    frame.expecting_key = false;
  }

  void Open(const YAML::Mark& mark, bool is_map) {
    if (!stack_.empty() && stack_.back().is_map && stack_.back().expecting_key) {
      Fail(mark, Path(), "a mapping key must be a plain value, not a list or mapping");
    }
    if (stack_.size() >= kMaxDepth) Fail(mark, Path(), "nested deeper than " + std::to_string(kMaxDepth) + " levels");
    Frame frame;
    frame.is_map = is_map;
    stack_.push_back(std::move(frame));
  }

  void Close() {
    stack_.pop_back();
    // The closed collection was the value of its parent map's key.
    if (!stack_.empty() && stack_.back().is_map) stack_.back().expecting_key = true;
  }

  const std::string& source_;
  std::vector<Frame> stack_;
};

}  // namespace

YAML::Node ParseYamlStrictly(const std::string& text, const std::string& source) {
  try {
    std::istringstream in(text);
    YAML::Parser parser(in);
    StrictChecker checker(source);
    while (parser.HandleNextDocument(checker)) {
    }
    return YAML::Load(text);
  } catch (const YAML::Exception& e) {
    throw InputError(source, static_cast<std::size_t>(e.mark.line + 1), "", "YAML: " + e.msg);
  }
}

YAML::Node LoadYamlFileStrictly(const std::filesystem::path& file) {
  return ParseYamlStrictly(ReadFile(file), file.string());
}

bool IsQuotedYamlScalar(const YAML::Node& node) { return node.IsScalar() && node.Tag() == "!"; }

}  // namespace terrafe
