#include "phonemenet/core/config.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"

namespace fs = std::filesystem;

namespace phonemenet {

std::string ConfigLocation::str() const {
  if (line > 0) return file + ":" + std::to_string(line);
  return file;
}

ConfigLocation ConfigSource::locate(const std::string& key_path) const {
  std::string p = key_path;
  while (!p.empty()) {
    auto it = locations.find(p);
    if (it != locations.end()) return it->second;
    auto dot = p.rfind('.');
    if (dot == std::string::npos) break;
    p = p.substr(0, dot);
  }
  return ConfigLocation{main_file.empty() ? std::string("<config>") : main_file, 0};
}

namespace config_detail {

// Whole file through core/bytes; a missing or unreadable file is a ConfigError with `message`.
std::string read_config_text(const std::string& path, const std::string& message) {
  try {
    return read_file_bytes(path);
  } catch (const DataError& e) {
    throw ConfigError(message + " (" + e.what() + ")");
  }
}

std::string join_path(const std::string& prefix, const std::string& key) {
  return prefix.empty() ? key : prefix + "." + key;
}

// Records the location of every key below `node` (a map) into `out`.
void record_locations(const YAML::Node& node, const std::string& prefix, const std::string& file,
                      std::map<std::string, ConfigLocation>& out) {
  if (!node.IsMap()) return;
  for (auto it = node.begin(); it != node.end(); ++it) {
    const std::string key = it->first.Scalar();
    const std::string path = join_path(prefix, key);
    out[path] = ConfigLocation{file, it->first.Mark().line + 1};
    if (it->second.IsMap()) record_locations(it->second, path, file, out);
  }
}

void erase_below(std::map<std::string, ConfigLocation>& locs, const std::string& path) {
  const std::string pre = path + ".";
  for (auto it = locs.lower_bound(pre); it != locs.end() && it->first.compare(0, pre.size(), pre) == 0;) {
    it = locs.erase(it);
  }
}

// Deep merge: maps merge key by key, anything else in `over` replaces `base`.
// Builds fresh map nodes; leaves are shared with the parsed documents (marks kept).
YAML::Node merge(const YAML::Node& base, const YAML::Node& over) {
  if (!base.IsMap() || !over.IsMap()) return over;
  YAML::Node out(YAML::NodeType::Map);
  for (auto it = base.begin(); it != base.end(); ++it) out[it->first.Scalar()] = it->second;
  for (auto it = over.begin(); it != over.end(); ++it) {
    const std::string key = it->first.Scalar();
    YAML::Node existing = out[key];
    if (existing.IsDefined() && existing.IsMap() && it->second.IsMap()) {
      out[key] = merge(existing, it->second);
    } else {
      out[key] = it->second;
    }
  }
  return out;
}

YAML::Node parse_yaml(const std::string& text, const std::string& name) {
  try {
    YAML::Node doc = YAML::Load(text);
    if (doc.IsNull()) return YAML::Node(YAML::NodeType::Map);
    if (!doc.IsMap()) {
      throw ConfigError(name + ":" + std::to_string(doc.Mark().line + 1) +
                        ": a config file must be a map of sections");
    }
    return doc;
  } catch (const YAML::Exception& e) {
    throw ConfigError(name + ":" + std::to_string(e.mark.line + 1) + ": invalid YAML: " + e.msg);
  }
}

void check_duplicate_keys(const YAML::Node& node, const std::string& prefix, const std::string& file) {
  if (!node.IsMap()) return;
  std::set<std::string> seen;
  for (auto it = node.begin(); it != node.end(); ++it) {
    if (!it->first.IsScalar()) {
      throw ConfigError(file + ":" + std::to_string(it->first.Mark().line + 1) + ": " + prefix +
                        ": keys must be plain scalars");
    }
    const std::string key = it->first.Scalar();
    if (!seen.insert(key).second) {
      throw ConfigError(file + ":" + std::to_string(it->first.Mark().line + 1) + ": " +
                        join_path(prefix, key) + ": duplicate key");
    }
    check_duplicate_keys(it->second, join_path(prefix, key), file);
  }
}

ConfigSource load_rec(const std::string& text, const std::string& name, const fs::path& base_dir,
                      std::vector<std::string>& stack) {
  YAML::Node doc = parse_yaml(text, name);
  check_duplicate_keys(doc, "", name);
  ConfigSource merged;
  merged.root = YAML::Node(YAML::NodeType::Map);
  merged.main_file = name;

  if (YAML::Node base = doc["base"]) {
    std::vector<std::string> bases;
    const int line = base.Mark().line + 1;
    auto where = name + ":" + std::to_string(line) + ": base";
    if (base.IsScalar()) {
      bases.push_back(base.Scalar());
    } else if (base.IsSequence()) {
      for (const auto& b : base) {
        if (!b.IsScalar()) throw ConfigError(where + ": expected a file path or a list of file paths");
        bases.push_back(b.Scalar());
      }
    } else {
      throw ConfigError(where + ": expected a file path or a list of file paths");
    }
    for (const auto& b : bases) {
      fs::path p = fs::path(b).is_absolute() ? fs::path(b) : base_dir / b;
      std::error_code ec;
      fs::path canon = fs::weakly_canonical(p, ec);
      const std::string key = ec ? p.string() : canon.string();
      if (std::find(stack.begin(), stack.end(), key) != stack.end()) {
        throw ConfigError(where + ": include cycle through " + quote(p.string()));
      }
      const std::string text =
          read_config_text(p.string(), where + ": cannot read included file " + quote(p.string()));
      stack.push_back(key);
      ConfigSource inc = load_rec(text, p.string(), p.parent_path(), stack);
      stack.pop_back();
      merged.root = merge(merged.root, inc.root);
      for (auto& kv : inc.locations) merged.locations[kv.first] = kv.second;
    }
    doc.remove("base");
  }
  // The including file overrides its bases; replaced (non-merged) keys lose old sub-locations.
  for (auto it = doc.begin(); it != doc.end(); ++it) {
    const std::string key = it->first.Scalar();
    YAML::Node existing = merged.root[key];
    if (!(existing.IsDefined() && existing.IsMap() && it->second.IsMap())) erase_below(merged.locations, key);
  }
  merged.root = merge(merged.root, doc);
  record_locations(doc, "", name, merged.locations);
  return merged;
}

}  // namespace config_detail

ConfigSource load_config_file(const std::string& path) {
  const std::string text = config_detail::read_config_text(path, path + ": cannot read config file");
  std::vector<std::string> stack;
  std::error_code ec;
  fs::path canon = fs::weakly_canonical(path, ec);
  stack.push_back(ec ? path : canon.string());
  ConfigSource src = config_detail::load_rec(text, path, fs::path(path).parent_path(), stack);
  src.main_file = path;
  return src;
}

ConfigSource load_config_string(const std::string& text, const std::string& name,
                                const std::string& base_dir) {
  std::vector<std::string> stack;
  ConfigSource src = config_detail::load_rec(text, name, base_dir, stack);
  src.main_file = name;
  return src;
}

void apply_config_overlay(ConfigSource& source, const std::string& section, const std::string& name) {
  const YAML::Node all = source.root[section];
  const std::string where = source.locate(section).str();
  if (!all.IsDefined() || all.IsNull() || !all.IsMap())
    throw ConfigError(where + ": " + section + ": no such section, so there is no " + quote(name) +
                      " to choose");
  std::vector<std::string> names;
  for (auto it = all.begin(); it != all.end(); ++it) names.push_back(it->first.Scalar());
  const YAML::Node over = all[name];
  if (!over.IsDefined()) {
    std::string list;
    for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
    throw ConfigError(where + ": " + section + ": unknown " + quote(name) + " (choices: " + list + ")");
  }
  const std::string path = section + "." + name;
  if (over.IsNull()) return;  // an empty entry: the rest as it is
  if (!over.IsMap())
    throw ConfigError(source.locate(path).str() + ": " + path + ": expected a map of overrides");
  // Replaced (non-merged) keys lose their old sub-locations, as with base includes.
  for (auto it = over.begin(); it != over.end(); ++it) {
    const std::string key = it->first.Scalar();
    const YAML::Node existing = source.root[key];
    if (!(existing.IsDefined() && existing.IsMap() && it->second.IsMap()))
      config_detail::erase_below(source.locations, key);
  }
  source.root = config_detail::merge(source.root, over);
  const std::string pre = path + ".";
  std::vector<std::pair<std::string, ConfigLocation>> moved;
  for (auto it = source.locations.lower_bound(pre);
       it != source.locations.end() && it->first.compare(0, pre.size(), pre) == 0; ++it)
    moved.emplace_back(it->first.substr(pre.size()), it->second);
  for (auto& kv : moved) source.locations[kv.first] = kv.second;
}

void apply_override(ConfigSource& source, const std::string& assignment) {
  const std::string where = "--set " + assignment;
  auto eq = assignment.find('=');
  if (eq == std::string::npos) throw ConfigError(where + ": expected key.path=value");
  const std::string key_path = assignment.substr(0, eq);
  const std::string value_text = assignment.substr(eq + 1);
  if (key_path.empty()) throw ConfigError(where + ": empty key");
  std::vector<std::string> parts;
  std::stringstream ss(key_path);
  for (std::string part; std::getline(ss, part, '.');) {
    if (part.empty()) throw ConfigError(where + ": empty component in key path " + quote(key_path));
    parts.push_back(part);
  }
  if (key_path.back() == '.') throw ConfigError(where + ": empty component in key path " + quote(key_path));
  YAML::Node value;
  try {
    value = value_text.empty() ? YAML::Node(std::string()) : YAML::Load(value_text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(where + ": value is not valid YAML: " + e.msg);
  }
  // Walk down, creating sections; rebuild maps so that base-file nodes are not mutated.
  std::vector<YAML::Node> chain{source.root};
  std::string prefix;
  for (size_t i = 0; i + 1 < parts.size(); ++i) {
    prefix = config_detail::join_path(prefix, parts[i]);
    YAML::Node child = chain.back()[parts[i]];
    if (!child.IsDefined() || child.IsNull()) {
      child = YAML::Node(YAML::NodeType::Map);
    } else if (!child.IsMap()) {
      throw ConfigError(where + ": " + prefix + " is a value, not a section (" + source.locate(prefix).str() +
                        ")");
    } else {
      child = config_detail::merge(child, YAML::Node(YAML::NodeType::Map));
    }
    chain.push_back(child);
  }
  chain.back()[parts.back()] = value;
  for (size_t i = chain.size() - 1; i > 0; --i) chain[i - 1][parts[i - 1]] = chain[i];
  config_detail::erase_below(source.locations, key_path);
  source.locations[key_path] = ConfigLocation{where, 0};
  for (size_t i = 1; i < parts.size(); ++i) {
    std::string p;
    for (size_t j = 0; j < i; ++j) p = config_detail::join_path(p, parts[j]);
    if (!source.locations.count(p)) source.locations[p] = ConfigLocation{where, 0};
  }
}

size_t edit_distance(const std::string& a, const std::string& b) {
  // Optimal string alignment distance: insertions, deletions, substitutions and
  // adjacent transpositions ("rnu" -> "run") each cost 1.
  const size_t n = a.size(), m = b.size();
  std::vector<std::vector<size_t>> d(n + 1, std::vector<size_t>(m + 1));
  for (size_t i = 0; i <= n; ++i) d[i][0] = i;
  for (size_t j = 0; j <= m; ++j) d[0][j] = j;
  for (size_t i = 1; i <= n; ++i) {
    for (size_t j = 1; j <= m; ++j) {
      const size_t cost = a[i - 1] == b[j - 1] ? 0 : 1;
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) {
        d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
      }
    }
  }
  return d[n][m];
}

std::string closest_match(const std::string& key, const std::vector<std::string>& candidates) {
  std::string best;
  size_t best_d = std::numeric_limits<size_t>::max();
  for (const auto& c : candidates) {
    size_t d = edit_distance(key, c);
    if (d < best_d) {
      best_d = d;
      best = c;
    }
  }
  const size_t limit = std::max<size_t>(1, std::min<size_t>(3, (key.size() + 2) / 3));
  if (best.empty() || best_d > limit) return "";
  return best;
}

// ---------------------------------------------------------------------------------------
// ConfigReader

ConfigReader::ConfigReader(const ConfigSource& source)
    : ConfigReader(source, source.root, "", YAML::Node(YAML::NodeType::Map)) {}

ConfigReader::ConfigReader(const ConfigSource& source, YAML::Node node, std::string path, YAML::Node resolved)
    : source_(&source), node_(std::move(node)), path_(std::move(path)), resolved_(std::move(resolved)) {}

std::string ConfigReader::path_of(const std::string& key) const {
  return config_detail::join_path(path_, key);
}

std::optional<YAML::Node> ConfigReader::lookup(const std::string& key) const {
  if (!node_.IsDefined() || !node_.IsMap()) return std::nullopt;
  for (auto it = node_.begin(); it != node_.end(); ++it) {
    if (it->first.Scalar() == key) return it->second;
  }
  return std::nullopt;
}

bool ConfigReader::has(const std::string& key) const {
  auto n = lookup(key);
  return n && !n->IsNull();
}

void ConfigReader::ignore(const std::string& key) {
  known_.push_back(key);
}

void ConfigReader::fail(const std::string& key, const std::string& message) const {
  const std::string p = path_of(key);
  throw ConfigError(source_->locate(p).str() + ": " + p + ": " + message);
}

namespace config_detail {

std::string describe_node(const YAML::Node& n) {
  if (n.IsScalar()) return quote(n.Scalar());
  if (n.IsSequence()) return "a list";
  if (n.IsMap()) return "a map";
  return "nothing";
}

template <class T>
struct Convert;

template <>
struct Convert<std::string> {
  static const char* name() { return "a string"; }
  static bool from(const YAML::Node& n, std::string& out) {
    if (!n.IsScalar()) return false;
    out = n.Scalar();
    return true;
  }
};

template <>
struct Convert<bool> {
  static const char* name() { return "true or false"; }
  static bool from(const YAML::Node& n, bool& out) {
    if (!n.IsScalar()) return false;
    const std::string& s = n.Scalar();
    if (s == "true" || s == "True" || s == "TRUE") {
      out = true;
      return true;
    }
    if (s == "false" || s == "False" || s == "FALSE") {
      out = false;
      return true;
    }
    return false;
  }
};

inline bool parse_int64(const std::string& s, int64_t& out) {
  if (s.empty()) return false;
  errno = 0;
  char* end = nullptr;
  long long v = std::strtoll(s.c_str(), &end, 10);
  if (errno != 0 || end != s.c_str() + s.size()) return false;
  out = v;
  return true;
}

template <>
struct Convert<int64_t> {
  static const char* name() { return "an integer"; }
  static bool from(const YAML::Node& n, int64_t& out) { return n.IsScalar() && parse_int64(n.Scalar(), out); }
};

template <>
struct Convert<int> {
  static const char* name() { return "an integer"; }
  static bool from(const YAML::Node& n, int& out) {
    int64_t v;
    if (!n.IsScalar() || !parse_int64(n.Scalar(), v)) return false;
    if (v < std::numeric_limits<int>::min() || v > std::numeric_limits<int>::max()) return false;
    out = static_cast<int>(v);
    return true;
  }
};

template <>
struct Convert<double> {
  static const char* name() { return "a number"; }
  static bool from(const YAML::Node& n, double& out) {
    if (!n.IsScalar()) return false;
    const std::string& s = n.Scalar();
    if (s.empty()) return false;
    errno = 0;
    char* end = nullptr;
    double v = std::strtod(s.c_str(), &end);
    if (errno != 0 || end != s.c_str() + s.size() || !std::isfinite(v)) return false;
    out = v;
    return true;
  }
};

template <class E>
struct Convert<std::vector<E>> {
  static std::string list_name() { return std::string("a list of ") + Convert<E>::name(); }
  static const char* name() {
    static const std::string n = list_name();
    return n.c_str();
  }
  static bool from(const YAML::Node& n, std::vector<E>& out) {
    if (!n.IsSequence()) return false;
    out.clear();
    for (const auto& item : n) {
      E e;
      if (!Convert<E>::from(item, e)) return false;
      out.push_back(e);
    }
    return true;
  }
};

template <class T>
YAML::Node to_node(const T& v) {
  return YAML::Node(v);
}

}  // namespace config_detail

template <class T>
std::optional<T> ConfigReader::optional(const std::string& key) {
  known_.push_back(key);
  auto n = lookup(key);
  if (!n || n->IsNull()) {
    resolved_[key] = YAML::Node(YAML::NodeType::Null);
    return std::nullopt;
  }
  T value;
  if (!config_detail::Convert<T>::from(*n, value)) {
    fail(key, std::string("expected ") + config_detail::Convert<T>::name() + ", got " +
                  config_detail::describe_node(*n));
  }
  resolved_[key] = config_detail::to_node(value);
  return value;
}

template <class T>
T ConfigReader::required(const std::string& key) {
  auto n = lookup(key);
  if (!n || n->IsNull()) {
    known_.push_back(key);
    const std::string where = source_->locate(n ? path_of(key) : path_).str();
    throw ConfigError(where + ": " + path_of(key) +
                      (n ? ": required key has no value" : ": required key is missing"));
  }
  return *optional<T>(key);
}

template <class T>
T ConfigReader::get(const std::string& key, const T& default_value) {
  auto n = lookup(key);
  if (n && n->IsNull()) fail(key, "has no value (remove the key to use the default)");
  std::optional<T> v = optional<T>(key);
  if (!v) {
    resolved_[key] = config_detail::to_node(default_value);
    return default_value;
  }
  return *v;
}

std::string ConfigReader::choice(const std::string& key, const std::string& default_value,
                                 const std::vector<std::string>& allowed) {
  std::string v = get<std::string>(key, default_value);
  if (std::find(allowed.begin(), allowed.end(), v) == allowed.end()) {
    std::string list;
    for (const auto& a : allowed) list += (list.empty() ? "" : "|") + a;
    std::string hint = closest_match(v, allowed);
    fail(key, "expected one of " + list + ", got " + quote(v) +
                  (hint.empty() ? "" : "; did you mean " + quote(hint) + "?"));
  }
  return v;
}

ConfigReader ConfigReader::section(const std::string& key) {
  known_.push_back(key);
  auto n = lookup(key);
  YAML::Node child_resolved(YAML::NodeType::Map);
  resolved_[key] = child_resolved;
  if (!n || n->IsNull()) {
    return ConfigReader(*source_, YAML::Node(YAML::NodeType::Map), path_of(key), child_resolved);
  }
  if (!n->IsMap()) fail(key, "expected a section (a map of keys), got " + config_detail::describe_node(*n));
  return ConfigReader(*source_, *n, path_of(key), child_resolved);
}

void ConfigReader::finish() {
  if (!node_.IsDefined() || !node_.IsMap()) return;
  for (auto it = node_.begin(); it != node_.end(); ++it) {
    const std::string key = it->first.Scalar();
    if (std::find(known_.begin(), known_.end(), key) != known_.end()) continue;
    std::vector<std::string> known = known_;
    std::sort(known.begin(), known.end());
    known.erase(std::unique(known.begin(), known.end()), known.end());
    std::string hint = closest_match(key, known);
    std::string list;
    for (const auto& k : known) list += (list.empty() ? "" : ", ") + k;
    const std::string p = path_of(key);
    throw ConfigError(source_->locate(p).str() + ": " + p + ": unknown key" +
                      (hint.empty() ? "" : "; did you mean " + quote(hint) + "?") +
                      (list.empty() ? " (this section takes no keys)" : " (known: " + list + ")"));
  }
}

#define PHONEMENET_CONFIG_INSTANTIATE(T)                         \
  template T ConfigReader::required<T>(const std::string&);      \
  template T ConfigReader::get<T>(const std::string&, const T&); \
  template std::optional<T> ConfigReader::optional<T>(const std::string&);

PHONEMENET_CONFIG_INSTANTIATE(bool)
PHONEMENET_CONFIG_INSTANTIATE(int)
PHONEMENET_CONFIG_INSTANTIATE(int64_t)
PHONEMENET_CONFIG_INSTANTIATE(double)
PHONEMENET_CONFIG_INSTANTIATE(std::string)
PHONEMENET_CONFIG_INSTANTIATE(std::vector<int>)
PHONEMENET_CONFIG_INSTANTIATE(std::vector<int64_t>)
PHONEMENET_CONFIG_INSTANTIATE(std::vector<double>)
PHONEMENET_CONFIG_INSTANTIATE(std::vector<std::string>)
#undef PHONEMENET_CONFIG_INSTANTIATE

std::string emit_yaml(const YAML::Node& node) {
  YAML::Emitter out;
  out << node;
  return std::string(out.c_str()) + "\n";
}

}  // namespace phonemenet
