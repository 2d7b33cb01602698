// Sizes read from files that would wrap or overflow (the codecs' checked arithmetic, core/checked.h):
// shapes whose product does not fit, offsets that wrap to the start of the file. Each is a FormatError
// naming the file, never a torch error, a crash or a silent read of the wrong bytes.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <cstdint>
#include <cstring>
#include <functional>
#include <string>

#include "datasets/cache.h"
#include "datasets/corpus.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/safetensors.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

/// An .npy v1.0 file with this header dict and data.
std::string npy(const std::string& dict, const std::string& data = "") {
  std::string h = dict;
  while ((10 + h.size() + 1) % 64) h.push_back(' ');
  h.push_back('\n');
  std::string out("\x93NUMPY\x01\x00", 8);
  out.push_back(static_cast<char>(h.size() & 0xff));
  out.push_back(static_cast<char>(h.size() >> 8));
  return out + h + data;
}

/// A safetensors file with this JSON header and data.
std::string safetensors(const std::string& header, const std::string& data = "") {
  std::string out;
  const uint64_t n = header.size();
  out.append(reinterpret_cast<const char*>(&n), 8);
  return out + header + data;
}

// An empty array (a 0 in its shape) whose other dimensions multiply past 2^63: LibTorch cannot even make
// its strides, so it is a file error, not a torch one.
TEST(CodecSizes, EmptyShapesWhoseProductOverflowsAreRefused) {
  PN_EXPECT_THROW_WITH(
      parse_npy(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (0, 4611686018427387904, 4), }"),
                "z.npy"),
      FormatError, "z.npy@");
  PN_EXPECT_THROW_WITH(
      parse_npy(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (4611686018427387904, 4, 0), }"),
                "z.npy"),
      FormatError,
      "shape (4611686018427387904, 4, 0) of '<f4' is empty, but its other dimensions multiply past 2^63 "
      "bytes");
  PN_EXPECT_THROW_WITH(
      parse_safetensors(
          safetensors(R"({"t":{"dtype":"F32","shape":[0,4611686018427387904,4],"data_offsets":[0,0]}})"),
          "z.st"),
      FormatError, "z.st@");
  PN_EXPECT_THROW_WITH(
      parse_safetensors(
          safetensors(R"({"t":{"dtype":"F32","shape":[3037000500,3037000500,0],"data_offsets":[0,0]}})"),
          "z.st"),
      FormatError,
      "tensor 't': shape '[3037000500,3037000500,0]' is empty, but its other dimensions multiply");
  // Empty arrays with sane shapes still read.
  EXPECT_EQ(parse_npy(npy("{'descr': '<f4', 'fortran_order': False, 'shape': (0, 52), }"), "e.npy").sizes(),
            torch::IntArrayRef({0, 52}));
  EXPECT_EQ(parse_safetensors(
                safetensors(R"({"t":{"dtype":"F32","shape":[0,1000000],"data_offsets":[0,0]}})"), "e.st")
                .tensors[0]
                .second.sizes(),
            torch::IntArrayRef({0, 1000000}));
}

/// A one-sample corpus cache.
std::string tiny_cache() {
  PreparedCorpus c;
  c.format = "arkit";
  c.motion_kind = "weights";
  c.subjects = {"S01"};
  Sample s;
  s.utterance = "S01/u1";
  s.text = "hi";
  s.phones = {"sil"};
  s.durations = {4};
  s.weights = torch::zeros({4, 52});
  c.samples = {s};
  c.splits = {Split::kTrain};
  c.utterances = 1;
  c.source_frames = 4;
  return encode_corpus_cache(c, "fp");
}

/// `cache` with its header rewritten by `change` (which sees the header's final file offset of the data).
std::string with_header(const std::string& cache,
                        const std::function<void(nlohmann::json&, uint64_t)>& change) {
  uint64_t hlen = 0;
  std::memcpy(&hlen, cache.data() + 16, 8);
  nlohmann::json h = nlohmann::json::parse(cache.substr(24, hlen));
  std::string text;
  for (int pass = 0; pass < 2; ++pass) {  // the data start depends on the header's length
    text = h.dump();
    text.append((8 - text.size() % 8) % 8, ' ');
    change(h, 24 + text.size());
  }
  text = h.dump();
  text.append((8 - text.size() % 8) % 8, ' ');
  std::string out = cache.substr(0, 16);
  const uint64_t n = text.size();
  out.append(reinterpret_cast<const char*>(&n), 8);
  return out + text + cache.substr(24 + hlen);
}

// An array offset that wraps base + offset around to 0: the old check passed and the reader took the
// file's first bytes as the array.
TEST(CodecSizes, CacheArrayOffsetsThatWrapAreRefused) {
  const std::string cache = tiny_cache();
  EXPECT_NO_THROW(parse_corpus_cache(cache, "c.pncache"));
  const std::string wrapped = with_header(cache, [](nlohmann::json& h, uint64_t base) {
    h["arrays"]["samples"]["offset"] = 0 - base;  // base + offset == 2^64 == 0
  });
  PN_EXPECT_THROW_WITH(parse_corpus_cache(wrapped, "c.pncache"), FormatError,
                       "array 'samples' runs past the end of the file");
  const std::string huge = with_header(
      cache, [](nlohmann::json& h, uint64_t) { h["arrays"]["motion"]["bytes"] = UINT64_MAX - 7; });
  PN_EXPECT_THROW_WITH(parse_corpus_cache(huge, "c.pncache"), FormatError,
                       "array 'motion' runs past the end");
  // frames × dim that wraps to the motion array's 208 elements: (2^62 + 52) × 4 = 2^64 + 208.
  const std::string frames = with_header(cache, [](nlohmann::json& h, uint64_t) {
    h["frames"] = (int64_t{1} << 62) + 52;
    h["dim"] = 4;
  });
  PN_EXPECT_THROW_WITH(parse_corpus_cache(frames, "c.pncache"), FormatError, "inconsistent array sizes");
}

}  // namespace
}  // namespace phonemenet
