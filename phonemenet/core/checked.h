#pragma once
/// Checked size arithmetic for the codecs: every size, offset and count read from a file goes through
/// these before it is compared, allocated or used to index, so a hostile value cannot wrap around
/// (count × 4 == 0 for count 2^62) or overflow a signed sum (offset + length past INT64_MAX).
///
///   size_t end = 0;
///   if (!checked_add(at, size_t{8} + len, &end) || end > bytes.size()) ...   // no throw
///   const uint64_t n = checked_mul(count, item, "a.glb", "accessors[3].count * 4");  // FormatError
///
/// Both forms refuse a negative operand (for signed types): a size is never negative. Any integral type;
/// the two operands share it (cast first, with checked_cast where the value may not fit).
#include <cstdint>
#include <limits>
#include <string>
#include <type_traits>

#include "phonemenet/core/errors.h"

namespace phonemenet {

namespace checked_detail {

template <typename T>
std::string show(T v) {
  return std::to_string(v);
}

[[noreturn]] inline void fail(const std::string& where, const std::string& what, const std::string& why) {
  throw FormatError(where, 0, what.empty() ? why : what + ": " + why);
}

template <typename T>
constexpr bool negative(T v) {
  if constexpr (std::is_signed<T>::value) {
    return v < 0;
  } else {
    (void)v;
    return false;
  }
}

// "does not fit in a signed 64-bit size" or ": a size cannot be negative".
template <typename T, typename... V>
std::string why(V... operands) {
  if ((negative(operands) || ...)) return ": a size cannot be negative";
  return std::string(" does not fit in ") + (std::is_signed<T>::value ? "a signed " : "an unsigned ") +
         std::to_string(8 * sizeof(T)) + "-bit size";
}

}  // namespace checked_detail

/// *out = a + b and true when a, b >= 0 and the sum fits in T; false (and *out untouched) otherwise.
template <typename T>
[[nodiscard]] bool checked_add(T a, T b, T* out) {
  static_assert(std::is_integral<T>::value, "checked_add: integral types only");
  if (checked_detail::negative(a) || checked_detail::negative(b)) return false;
  T r{};
  if (__builtin_add_overflow(a, b, &r)) return false;
  *out = r;
  return true;
}

/// *out = a * b and true when a, b >= 0 and the product fits in T; false (and *out untouched) otherwise.
template <typename T>
[[nodiscard]] bool checked_mul(T a, T b, T* out) {
  static_assert(std::is_integral<T>::value, "checked_mul: integral types only");
  if (checked_detail::negative(a) || checked_detail::negative(b)) return false;
  T r{};
  if (__builtin_mul_overflow(a, b, &r)) return false;
  *out = r;
  return true;
}

/// a + b, or FormatError "where: what: a + b does not fit in a signed 64-bit size".
template <typename T>
T checked_add(T a, T b, const std::string& where, const std::string& what) {
  T r{};
  if (!checked_add(a, b, &r)) {
    checked_detail::fail(
        where, what,
        checked_detail::show(a) + " + " + checked_detail::show(b) + checked_detail::why<T>(a, b));
  }
  return r;
}

/// a * b, or FormatError "where: what: a * b does not fit in a signed 64-bit size".
template <typename T>
T checked_mul(T a, T b, const std::string& where, const std::string& what) {
  T r{};
  if (!checked_mul(a, b, &r)) {
    checked_detail::fail(
        where, what,
        checked_detail::show(a) + " * " + checked_detail::show(b) + checked_detail::why<T>(a, b));
  }
  return r;
}

/// *out = v converted to To and true when v is representable (and not negative); false otherwise.
template <typename To, typename From>
[[nodiscard]] bool checked_cast(From v, To* out) {
  static_assert(std::is_integral<To>::value && std::is_integral<From>::value, "checked_cast: integral types");
  if (checked_detail::negative(v)) return false;
  using U = std::make_unsigned_t<From>;
  if (static_cast<U>(v) > static_cast<std::make_unsigned_t<To>>(std::numeric_limits<To>::max())) return false;
  *out = static_cast<To>(v);
  return true;
}

/// v as To, or FormatError "where: what: v is negative or does not fit".
template <typename To, typename From>
To checked_cast(From v, const std::string& where, const std::string& what) {
  To r{};
  if (!checked_cast(v, &r))
    checked_detail::fail(where, what, checked_detail::show(v) + checked_detail::why<To>(v));
  return r;
}

}  // namespace phonemenet
