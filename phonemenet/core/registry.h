#pragma once
/// A named list that starts with built-in entries and takes more at run time (a plug-in's, a test's
/// toy): the metric table (evaluation/metric_table.h), the stage sections (config/train_config.h),
/// the model families (train/family.h). Entries keep their order (built-ins first); a key is taken
/// once; built-ins cannot be removed. Not thread-safe: add and remove before work starts.
///
///   Registry<MetricDef> r([] { return builtin_metrics(); }, [](const MetricDef& d) { return d.key; },
///   "metric"); r.add(toy);  r.find("toy");  r.remove("toy");
#include <cstddef>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"

namespace phonemenet {

template <class T>
class Registry {
 public:
  using KeyOf = std::function<std::string(const T&)>;
  /// `builtins` makes the first entries (called once, on first use); `what` names an entry in messages.
  Registry(std::function<std::vector<T>()> builtins, KeyOf key_of, std::string what)
      : builtins_(std::move(builtins)), key_of_(std::move(key_of)), what_(std::move(what)) {}

  const std::vector<T>& all() const {
    init();
    return items_;
  }
  /// The entry whose key is `key`, or nullptr.
  const T* find(const std::string& key) const {
    for (const T& x : all())
      if (key_of_(x) == key) return &x;
    return nullptr;
  }
  /// Appends `item`; ConfigError when its key is taken.
  void add(T item) {
    if (find(key_of_(item)))
      throw ConfigError("a " + what_ + " named " + quote(key_of_(item)) + " exists already");
    items_.push_back(std::move(item));
  }
  /// Removes the added entry `key` (nothing when there is none); ConfigError for a built-in.
  void remove(const std::string& key) {
    init();
    for (size_t i = 0; i < items_.size(); ++i)
      if (key_of_(items_[i]) == key) {
        if (i < builtin_count_) throw ConfigError(quote(key) + " is a built-in " + what_ + " and stays");
        items_.erase(items_.begin() + static_cast<std::ptrdiff_t>(i));
        return;
      }
  }

 private:
  void init() const {
    if (initialised_) return;
    initialised_ = true;
    items_ = builtins_();
    builtin_count_ = items_.size();
  }
  std::function<std::vector<T>()> builtins_;
  KeyOf key_of_;
  std::string what_;
  mutable std::vector<T> items_;
  mutable size_t builtin_count_ = 0;
  mutable bool initialised_ = false;
};

}  // namespace phonemenet
