// Strict YAML reading (core/yaml.h): one document, no duplicate keys, no tags, no aliases.
#include "terrafe/core/yaml.h"

#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include "terrafe/core/error.h"

namespace terrafe {
namespace {

struct Refused {
  std::string yaml, field, reason;
  std::size_t line;
};

TEST(StrictYaml, ReadsOrdinaryConfigurations) {
  const YAML::Node root = ParseYamlStrictly(
      "a: 1\nb: {c: [1, 2, {d: x}], e: \"quoted\"}\nlist:\n  - k: 1\n  - k: 2\n# comment\n", "f.yaml");
  EXPECT_EQ(root["a"].as<int>(), 1);
  EXPECT_EQ(root["b"]["c"][2]["d"].as<std::string>(), "x");
  EXPECT_TRUE(IsQuotedYamlScalar(root["b"]["e"]));
  EXPECT_FALSE(IsQuotedYamlScalar(root["a"]));
  EXPECT_EQ(root["list"][1]["k"].as<int>(), 2);  // the same key in two mappings is fine
  EXPECT_TRUE(ParseYamlStrictly("", "f.yaml").IsNull());
  EXPECT_TRUE(ParseYamlStrictly("# only a comment\n", "f.yaml").IsNull());
  EXPECT_EQ(ParseYamlStrictly("---\na: 1\n", "f.yaml")["a"].as<int>(), 1);
}

TEST(StrictYaml, RefusesWhatReadsDifferentlyFromHowItLooks) {
  const std::vector<Refused> cases = {
      {"a: 1\nb: 2\na: 3\n", "a", "duplicate key (first given on line 1)", 3},
      {"top:\n  x: {k: 1, k: 2}\n", "top.x.k", "duplicate key", 2},
      {"list:\n  - {k: 1}\n  - {k: 1, j: 2, k: 3}\n", "list.k", "duplicate key", 3},
      {"a: 1\n---\na: 2\n", "", "a second YAML document", 2},
      {"a: !!str 16\n", "a", "explicit YAML tags (!!str)", 1},
      {"a: !!int \"16\"\n", "a", "explicit YAML tags (!!int)", 1},
      {"a: !!map {b: 1}\n", "a", "explicit YAML tags (!!map)", 1},
      {"a: !local x\n", "a", "explicit YAML tags (!local)", 1},
      {"a: &x 1\nb: *x\n", "b", "aliases", 2},
      {"? [1, 2]\n: 3\n", "", "a mapping key must be a plain value", 1},
      {"a: [1, 2\n", "", "YAML:", 2},
  };
  for (const auto& c : cases) {
    try {
      ParseYamlStrictly(c.yaml, "conf.yaml");
      ADD_FAILURE() << "accepted:\n" << c.yaml;
    } catch (const InputError& e) {
      EXPECT_EQ(e.file(), "conf.yaml");
      EXPECT_EQ(e.field(), c.field) << c.yaml << e.what();
      EXPECT_EQ(e.line(), c.line) << c.yaml << e.what();
      EXPECT_NE(e.reason().find(c.reason), std::string::npos) << c.yaml << e.what();
    }
  }
}

TEST(StrictYaml, DeepNestingIsRefusedNotAStackOverflow) {
  const std::string deep = std::string(100000, '[') + std::string(100000, ']');
  EXPECT_THROW(ParseYamlStrictly(deep, "deep.yaml"), InputError);
}

}  // namespace
}  // namespace terrafe
