// libFuzzer target: TextGrid reader; whatever parses must round-trip through both writers.
#include <cstddef>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/textgrid.h"

namespace phonemenet::fuzz_textgrid_detail {

bool same(const TextGrid& a, const TextGrid& b) {
  if (a.xmin != b.xmin || a.xmax != b.xmax || a.tiers.size() != b.tiers.size()) return false;
  for (size_t k = 0; k < a.tiers.size(); ++k) {
    const auto &x = a.tiers[k], &y = b.tiers[k];
    if (x.name != y.name || x.is_interval != y.is_interval || x.xmin != y.xmin || x.xmax != y.xmax ||
        x.intervals.size() != y.intervals.size() || x.points.size() != y.points.size())
      return false;
    for (size_t i = 0; i < x.intervals.size(); ++i)
      if (x.intervals[i].xmin != y.intervals[i].xmin || x.intervals[i].xmax != y.intervals[i].xmax ||
          x.intervals[i].text != y.intervals[i].text)
        return false;
    for (size_t i = 0; i < x.points.size(); ++i)
      if (x.points[i].time != y.points[i].time || x.points[i].mark != y.points[i].mark) return false;
  }
  return true;
}

}  // namespace phonemenet::fuzz_textgrid_detail

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace pn = phonemenet;
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  pn::TextGrid tg;
  try {
    tg = pn::parse_textgrid(bytes, "fuzz.TextGrid");
  } catch (const pn::Error&) {
    return 0;
  }
  for (bool short_format : {false, true}) {
    const pn::TextGrid back = pn::parse_textgrid(pn::encode_textgrid(tg, short_format), "rt");
    if (!pn::fuzz_textgrid_detail::same(tg, back)) __builtin_trap();
  }
  return 0;
}
