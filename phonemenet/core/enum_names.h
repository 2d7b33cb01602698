#pragma once
/// An enum's names as one table, so that its name and parse functions cannot drift apart (each used
/// to have its own switch, fallback and message):
///
///   constexpr NamedValue<LatentMode> kLatentModes[] = {
///       {LatentMode::kPosterior, "posterior"}, {LatentMode::kPrior, "prior"}, {LatentMode::kMean, "mean"}};
///   std::string latent_mode_name(LatentMode m) { return enum_name(kLatentModes, m); }
///   LatentMode parse_latent_mode(const std::string& s) {
///     if (auto m = find_enum(kLatentModes, s)) return *m;
///     TORCH_CHECK(false, "unknown latent mode '", s, "' (expected ", enum_choices(kLatentModes), ")");
///   }
///
/// A value missing from its table is a programming error (std::logic_error), never a silent default.
#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>

namespace phonemenet {

template <typename E>
struct NamedValue {
  E value;
  const char* name;
};

/// The name of `value` in `table`; std::logic_error when the table lacks it.
template <typename E, size_t N>
std::string enum_name(const NamedValue<E> (&table)[N], E value) {
  for (const NamedValue<E>& e : table)
    if (e.value == value) return e.name;
  throw std::logic_error("enum value " + std::to_string(static_cast<long long>(value)) +
                         " has no name in its table (expected " + std::string(table[0].name) + "…)");
}

/// The value named `name` in `table` (exact, case-sensitive), or nullopt.
template <typename E, size_t N>
std::optional<E> find_enum(const NamedValue<E> (&table)[N], const std::string& name) {
  for (const NamedValue<E>& e : table)
    if (name == e.name) return e.value;
  return std::nullopt;
}

/// The names for an error message, in table order: "a", "a or b", "a, b or c".
template <typename E, size_t N>
std::string enum_choices(const NamedValue<E> (&table)[N]) {
  std::string s;
  for (size_t i = 0; i < N; ++i) s += (i == 0 ? "" : i + 1 == N ? " or " : ", ") + std::string(table[i].name);
  return s;
}

}  // namespace phonemenet
