// libFuzzer target: the .glb reader (formats/glb.h). parse_glb must return the chunks or throw
// FormatError; inspect_glb_bytes must return sane facts or throw DataError (never a JSON library
// error, a wrapped size or an out-of-bounds read).
//
// Two kinds of input, so that mutations reach the JSON checks (a raw .glb's header length rarely
// survives a mutation):
//   "glTF..."           a whole .glb, as it is;
//   anything else       JSON text, then optionally a 0 byte and the BIN chunk's bytes: wrapped into a
//                       .glb with correct lengths (scripts/fuzz_all.sh makes such seeds from tests/data/glb).
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/glb.h"

namespace {

void put_u32(std::string& s, uint32_t v) {
  s.append(reinterpret_cast<const char*>(&v), 4);
}

std::string wrap(const std::string& input) {
  const size_t cut = input.find('\0');
  std::string json = input.substr(0, cut), bin = cut == std::string::npos ? "" : input.substr(cut + 1);
  while (json.size() % 4) json.push_back(' ');
  while (bin.size() % 4) bin.push_back('\0');
  std::string out;
  put_u32(out, 0x46546C67u);
  put_u32(out, 2);
  put_u32(out, static_cast<uint32_t>(12 + 8 + json.size() + (bin.empty() ? 0 : 8 + bin.size())));
  put_u32(out, static_cast<uint32_t>(json.size()));
  put_u32(out, 0x4E4F534Au);
  out += json;
  if (!bin.empty()) {
    put_u32(out, static_cast<uint32_t>(bin.size()));
    put_u32(out, 0x004E4942u);
    out += bin;
  }
  return out;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string input(reinterpret_cast<const char*>(data), size);
  const std::string bytes = input.compare(0, 4, "glTF") == 0 ? input : wrap(input);
  try {
    const phonemenet::GlbChunks c = phonemenet::parse_glb(bytes, "fuzz.glb");
    if (c.json.size() + c.bin.size() > bytes.size()) __builtin_trap();
  } catch (const phonemenet::FormatError& e) {
    if (std::string(e.what()).rfind("fuzz.glb@", 0) != 0) __builtin_trap();  // names the file and offset
  }
  try {
    const phonemenet::GlbAnimationInfo info = phonemenet::inspect_glb_bytes(bytes, "fuzz.glb");
    if (info.frames < 1 || info.frames > phonemenet::kGlbMaxKeyframes || info.targets < 1 ||
        !std::isfinite(info.fps) || info.fps < 0)
      __builtin_trap();
  } catch (const phonemenet::DataError& e) {
    if (std::string(e.what()).rfind("fuzz.glb", 0) != 0) __builtin_trap();  // every message names the file
  }
  return 0;
}
