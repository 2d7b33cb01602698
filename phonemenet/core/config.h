#pragma once
/// Strict YAML configuration: files with `base:` includes, `--set key.path=value`
/// overrides, and a reader that converts a tree into plain options structs while
/// recording the resolved values (defaults filled in) for writing back out.
///
/// Typical use (see core/experiment.h for the top-level experiment config):
///   ConfigSource src = load_config_file("experiments/quickstart.yaml");
///   apply_override(src, "run.threads=4");
///   ConfigReader root(src);
///   ConfigReader run = root.section("run");
///   int threads = run.get<int>("threads", 2);
///   run.finish();  root.finish();   // unknown keys -> ConfigError with did-you-mean
///   std::string yaml = emit_yaml(root.resolved());
#include <yaml-cpp/yaml.h>

#include <map>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace phonemenet {

/// Where a key came from: a file and a 1-based line, or an override text (line 0).
struct ConfigLocation {
  std::string file;
  int line = 0;
  std::string str() const;  ///< "file:line" or "file"
};

/// A merged YAML tree plus the origin of every key path ("a.b.c").
struct ConfigSource {
  YAML::Node root;                                  ///< always a map
  std::map<std::string, ConfigLocation> locations;  ///< key path -> where it was written
  std::string main_file;                            ///< the file given by the user ("" for strings)

  /// Best location for a key path: the path itself, else its closest ancestor, else main_file.
  ConfigLocation locate(const std::string& key_path) const;
};

/// Reads a YAML file and its `base:` includes (a path, or a list of paths, relative to
/// the including file; later entries and the including file override earlier ones;
/// maps merge deeply, everything else is replaced). Include cycles are an error.
ConfigSource load_config_file(const std::string& path);

/// Same for YAML text; `name` appears in messages; includes resolve relative to `base_dir`.
ConfigSource load_config_string(const std::string& text, const std::string& name,
                                const std::string& base_dir = ".");

/// Applies one `key.path=value` override; the value is parsed as YAML ("3", "true",
/// "[1, 2]", "text"). Intermediate sections are created. Throws ConfigError when the
/// assignment has no '=' or an empty key, or when it descends into a non-map value.
void apply_override(ConfigSource& source, const std::string& assignment);

/// Merges the map `section.name` (e.g. `scales.tiny`) over the root, maps deeply as `base:` does, so
/// one file can carry variants of itself; the merged keys keep their file:line. ConfigError naming the
/// section and listing its entries when `name` is not one of them (or there is no such section).
void apply_config_overlay(ConfigSource& source, const std::string& section, const std::string& name);

/// Edit distance (byte-wise, adjacent transpositions count 1), for did-you-mean suggestions.
size_t edit_distance(const std::string& a, const std::string& b);

/// The closest candidate to `key` if it is plausibly a typo of it, else "".
std::string closest_match(const std::string& key, const std::vector<std::string>& candidates);

/// Strict reader over one map of a ConfigSource. Every accessor records the value
/// it returns (the default when the key is absent) into `resolved()`.
///
/// Supported T: bool, int, int64_t, double, std::string, and std::vector of int,
/// int64_t, double, std::string.
class ConfigReader {
 public:
  /// Reader for the root map of `source`. `source` must outlive the reader.
  explicit ConfigReader(const ConfigSource& source);

  /// Required key: ConfigError "file:line: path: required key 'x' is missing" when absent.
  template <class T>
  T required(const std::string& key);

  /// Optional key with a default.
  template <class T>
  T get(const std::string& key, const T& default_value);

  /// Optional key without a default; std::nullopt when absent (recorded as null).
  template <class T>
  std::optional<T> optional(const std::string& key);

  /// A string restricted to `allowed` ("expected one of a|b|c, got 'x'").
  std::string choice(const std::string& key, const std::string& default_value,
                     const std::vector<std::string>& allowed);

  /// A nested map; absent -> an empty section (all defaults). Not a map -> ConfigError.
  ConfigReader section(const std::string& key);

  /// True when the key is present (and not null).
  bool has(const std::string& key) const;

  /// Marks a key as known without reading it (for keys handled elsewhere, e.g. `base`).
  void ignore(const std::string& key);

  /// Rejects every key of this map that no accessor asked for:
  /// "file:line: a.b.hiden: unknown key; did you mean 'hidden'? (known: ...)".
  void finish();

  /// Throws ConfigError "location: path.key: message" (for range/validation checks).
  [[noreturn]] void fail(const std::string& key, const std::string& message) const;

  /// Full key path of `key` in this section ("model.vqvae.hidden").
  std::string path_of(const std::string& key) const;

  /// The resolved tree of this section (shared with the parent's resolved tree).
  YAML::Node resolved() const { return resolved_; }

 private:
  ConfigReader(const ConfigSource& source, YAML::Node node, std::string path, YAML::Node resolved);
  std::optional<YAML::Node> lookup(const std::string& key) const;
  const ConfigSource* source_;
  YAML::Node node_;
  std::string path_;
  YAML::Node resolved_;
  std::vector<std::string> known_;
};

/// YAML text of a tree (block style, keys in insertion order).
std::string emit_yaml(const YAML::Node& node);

}  // namespace phonemenet
