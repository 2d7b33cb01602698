// Splits: split names, the seeded sentence -> split assignment, split files.
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <filesystem>
#include <set>
#include <sstream>

#include "datasets/corpus.h"
#include "datasets/corpus_files.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

namespace corpus_detail {

std::string sentence_key(const Sample& s) {
  if (!s.text.empty()) return s.text;
  return "sentence:" + s.utterance.substr(s.utterance.find('/') + 1);
}

}  // namespace corpus_detail

const char* split_name(Split split) {
  switch (split) {
    case Split::kTrain:
      return "train";
    case Split::kVal:
      return "val";
    case Split::kTest:
      return "test";
  }
  return "?";
}

Split split_from_name(const std::string& name) {
  const std::string n = to_lower(trim(name));
  if (n == "train") return Split::kTrain;
  if (n == "val" || n == "validation" || n == "dev") return Split::kVal;
  if (n == "test") return Split::kTest;
  throw DataError("expected a split train|val|test, got " + quote(name));
}

std::map<std::string, Split> assign_splits(const std::vector<std::string>& sentence_keys,
                                           const std::vector<double>& ratios, int64_t seed) {
  TORCH_CHECK(ratios.size() == 3, "assign_splits: need 3 ratios");
  std::set<std::string> unique(sentence_keys.begin(), sentence_keys.end());
  std::vector<std::pair<uint64_t, std::string>> order;
  const uint64_t salt = splitmix64(static_cast<uint64_t>(seed));
  for (const auto& k : unique) order.push_back({splitmix64(fnv1a_64(k) ^ salt), k});
  std::sort(order.begin(), order.end());
  const int64_t n = static_cast<int64_t>(order.size());
  int64_t n_val = std::llround(n * ratios[1]), n_test = std::llround(n * ratios[2]);
  if (n >= 3) {
    if (ratios[1] > 0 && n_val == 0) n_val = 1;
    if (ratios[2] > 0 && n_test == 0) n_test = 1;
  }
  while (n_val + n_test > n || (ratios[0] > 0 && n - n_val - n_test < 1 && n_val + n_test > 0)) {
    if (n_test >= n_val && n_test > 0)
      --n_test;
    else
      --n_val;
  }
  const int64_t n_train = n - n_val - n_test;
  std::map<std::string, Split> out;
  for (int64_t i = 0; i < n; ++i)
    out[order[i].second] = i < n_train ? Split::kTrain : (i < n_train + n_val ? Split::kVal : Split::kTest);
  return out;
}

std::map<std::string, Split> parse_split_file(const std::string& bytes, const std::string& name) {
  std::map<std::string, Split> out;
  auto add = [&](const std::string& key, Split s, int64_t line) {
    auto [it, fresh] = out.emplace(key, s);
    if (!fresh && it->second != s)
      throw FormatError(
          name, line, quote(key) + " is listed in both " + split_name(it->second) + " and " + split_name(s));
  };
  const std::string ext = to_lower(std::filesystem::path(name).extension().string());
  if (ext == ".yaml" || ext == ".yml") {
    YAML::Node n;
    try {
      n = YAML::Load(bytes);
    } catch (const YAML::Exception& e) {
      throw FormatError(name, e.mark.line + 1, e.msg);
    }
    if (!n.IsMap()) throw FormatError(name, 1, "expected a map train/val/test -> list of keys");
    for (const auto& kv : n) {
      const int64_t line = kv.first.Mark().line + 1;
      Split s;
      try {
        s = split_from_name(kv.first.Scalar());
      } catch (const DataError&) {
        throw FormatError(name, line,
                          "unknown split " + quote(kv.first.Scalar()) + "; expected train|val|test");
      }
      if (!kv.second.IsSequence())
        throw FormatError(name, line, "expected a list of utterances or sentences");
      for (const auto& item : kv.second) {
        if (!item.IsScalar()) throw FormatError(name, item.Mark().line + 1, "expected a string");
        add(item.Scalar(), s, item.Mark().line + 1);
      }
    }
    return out;
  }
  std::istringstream in(bytes);
  std::string line;
  int64_t no = 0;
  while (std::getline(in, line)) {
    ++no;
    const std::string t = trim(line);
    if (t.empty() || t[0] == '#') continue;
    const size_t sp = t.find_first_of(" \t");
    if (sp == std::string::npos)
      throw FormatError(name, no, "expected 'train|val|test KEY', got " + quote(t));
    Split s;
    try {
      s = split_from_name(t.substr(0, sp));
    } catch (const DataError&) {
      throw FormatError(name, no, "unknown split " + quote(t.substr(0, sp)) + "; expected train|val|test");
    }
    add(trim(t.substr(sp)), s, no);
  }
  return out;
}

std::map<std::string, Split> read_split_file(const std::string& path) {
  return parse_split_file(read_file_bytes(path), path);
}

// ---------------------------------------------------------------------------------------------

std::string resolve_split_file(const DataConfig& data) {
  namespace fs = std::filesystem;
  const std::string& f = data.split_file;
  if (f.empty() || f == "ratios") return "";
  if (f == "auto") {
    const fs::path p = fs::path(data.root) / "splits.yaml";
    return fs::exists(p) ? p.string() : "";
  }
  const fs::path p(f);
  if (p.is_absolute()) {
    if (!fs::exists(p)) throw DataError("data.split_file " + quote(f) + ": no such file");
    return f;
  }
  std::vector<fs::path> tried;
  if (!data.root.empty()) tried.push_back(fs::path(data.root) / p);
  if (!data.config_dir.empty()) tried.push_back(fs::path(data.config_dir) / p);
  tried.push_back(p);
  std::string list;
  for (const auto& t : tried) {
    if (fs::exists(t)) return t.string();
    list += (list.empty() ? "" : ", ") + quote(t.string());
  }
  throw DataError("data.split_file " + quote(f) + ": not found (tried " + list +
                  "); use split_file: auto for ROOT/splits.yaml or \"\" for split_ratios");
}

}  // namespace phonemenet
