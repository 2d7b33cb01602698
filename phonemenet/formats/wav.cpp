// WAV audio through libsndfile: reading from a byte buffer with sf_open_virtual, writing
// PCM16 / PCM24 / float32 files. No resampling anywhere.
#include "phonemenet/formats/wav.h"

#include <sndfile.h>
#include <torch/types.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <sstream>
#include <vector>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/checked.h"
#include "phonemenet/core/errors.h"

namespace phonemenet {
namespace wav_detail {

struct Buffer {
  const std::string* bytes;
  sf_count_t pos = 0;
};

sf_count_t vio_len(void* user) {
  return static_cast<sf_count_t>(static_cast<Buffer*>(user)->bytes->size());
}

sf_count_t vio_seek(sf_count_t offset, int whence, void* user) {
  auto* b = static_cast<Buffer*>(user);
  const auto size = static_cast<sf_count_t>(b->bytes->size());
  sf_count_t base = 0;
  if (whence == SEEK_CUR) base = b->pos;
  if (whence == SEEK_END) base = size;
  // offset comes from the file's chunk sizes: base + offset must not overflow (checked, in int64).
  sf_count_t target = 0;
  if (offset >= 0) {
    if (!checked_add<sf_count_t>(base, offset, &target)) return -1;
  } else {
    if (offset < -base) return -1;  // before the start (base is 0..size)
    target = base + offset;
  }
  b->pos = std::min(target, size);
  return b->pos;
}

sf_count_t vio_read(void* ptr, sf_count_t count, void* user) {
  auto* b = static_cast<Buffer*>(user);
  const auto size = static_cast<sf_count_t>(b->bytes->size());
  const sf_count_t n = std::max<sf_count_t>(0, std::min(count, size - b->pos));
  if (n > 0) std::memcpy(ptr, b->bytes->data() + b->pos, static_cast<size_t>(n));
  b->pos += n;
  return n;
}

sf_count_t vio_write(const void*, sf_count_t, void*) {
  return 0;
}

sf_count_t vio_tell(void* user) {
  return static_cast<Buffer*>(user)->pos;
}

struct SndCloser {
  SNDFILE* f;
  ~SndCloser() {
    if (f != nullptr) sf_close(f);
  }
};

/// What is wrong with a RIFF/WAVE header that libsndfile refused ("" when nothing is found): its
/// message ("SF_INFO struct incomplete") names no field, this names the field, value and offset.
uint32_t riff_u32(const std::string& b, size_t o) {
  uint32_t v = 0;
  std::memcpy(&v, b.data() + o, 4);
  return v;
}

uint16_t riff_u16(const std::string& b, size_t o) {
  uint16_t v = 0;
  std::memcpy(&v, b.data() + o, 2);
  return v;
}

std::string riff_header_problem(const std::string& b) {
  auto u32 = [&](size_t o) { return riff_u32(b, o); };
  auto u16 = [&](size_t o) { return riff_u16(b, o); };
  if (b.size() < 12 || b.compare(0, 4, "RIFF") != 0 || b.compare(8, 4, "WAVE") != 0) return "";
  for (size_t o = 12; o + 8 <= b.size();) {
    const uint32_t len = u32(o + 4);
    if (b.compare(o, 4, "fmt ") == 0) {
      if (len < 16 || o + 8 + 16 > b.size())
        return "fmt chunk at byte " + std::to_string(o) + " is too short";
      const uint16_t channels = u16(o + 10), bits = u16(o + 22);
      const uint32_t rate = u32(o + 12);
      if (channels == 0) return "fmt chunk at byte " + std::to_string(o) + ": 0 channels";
      if (rate == 0) return "fmt chunk at byte " + std::to_string(o) + ": sample rate 0 Hz";
      if (bits == 0) return "fmt chunk at byte " + std::to_string(o) + ": 0 bits per sample";
      return "";
    }
    o += 8 + static_cast<size_t>(len) + (len & 1U);  // in size_t: 8 + 0xFFFFFFF8 must not wrap to 0
  }
  return "no fmt chunk";
}

}  // namespace wav_detail

void check_wav_not_cut(const std::string& b, const std::string& name) {
  using wav_detail::riff_u32;
  if (b.size() < 12 || b.compare(0, 4, "RIFF") != 0 || b.compare(8, 4, "WAVE") != 0) return;
  uint32_t byte_rate = 0;
  size_t at = 12;
  while (at <= b.size() - 8) {
    const uint64_t size = riff_u32(b, at + 4), body = at + 8;
    if (b.compare(at, 4, "fmt ") == 0 && size >= 16 && body + 16 <= b.size())
      byte_rate = riff_u32(b, body + 8);
    if (b.compare(at, 4, "data") == 0) {
      const uint64_t have = b.size() - body;
      if (size == 0 || size == 0xFFFFFFFFu || size <= have + 1) return;
      auto secs = [&](uint64_t n) {
        if (byte_rate == 0) return std::string();
        char buf[48];
        std::snprintf(buf, sizeof buf, " (%.2f s)", static_cast<double>(n) / byte_rate);
        return std::string(buf);
      };
      throw FormatError::at_offset(name, static_cast<int64_t>(at),
                                   "the file is cut: its data chunk promises " + std::to_string(size) +
                                       " bytes of audio" + secs(size) + " but the file holds " +
                                       std::to_string(have) + secs(have) + "; copy or export it again");
    }
    at = body + size + (size & 1);  // chunks are padded to an even size
  }
}

Audio decode_sound(const std::string& bytes, const std::string& name,
                   const std::function<void(const SoundHeader&)>& check) {
  namespace d = wav_detail;
  SF_VIRTUAL_IO vio{d::vio_len, d::vio_seek, d::vio_read, d::vio_write, d::vio_tell};
  d::Buffer buf{&bytes, 0};
  SF_INFO info;
  std::memset(&info, 0, sizeof(info));
  SNDFILE* f = sf_open_virtual(&vio, SFM_READ, &info, &buf);
  if (f == nullptr) {
    const std::string why = sf_strerror(nullptr), header = d::riff_header_problem(bytes);
    throw FormatError(name, 0,
                      header.empty() ? "not readable audio: libsndfile: " + why
                                     : "bad WAV header: " + header + " (libsndfile: " + why + ")");
  }
  d::SndCloser closer{f};
  check(SoundHeader{info.format & SF_FORMAT_TYPEMASK, info.channels, info.samplerate, info.frames});
  const int64_t frames = info.frames, channels = info.channels;
  std::vector<float> interleaved(checked_cast<size_t>(
      checked_mul<int64_t>(frames, channels, name, "frames * channels"), name, "frames * channels"));
  const sf_count_t got = frames > 0 ? sf_readf_float(f, interleaved.data(), frames) : 0;
  if (got != frames) {
    const std::string err = sf_strerror(f);
    throw FormatError(name, 0,
                      "truncated audio: header promises " + std::to_string(frames) + " frames, read " +
                          std::to_string(got) + " (libsndfile: " + err + ")");
  }
  Audio a;
  a.sample_rate = info.samplerate;
  a.samples = torch::empty({channels, frames}, torch::kFloat32);  // owns its memory (from_blob does not)
  a.samples.copy_(torch::from_blob(interleaved.data(), {frames, channels}, torch::kFloat32).t());
  return a;
}

Audio parse_wav(const std::string& bytes, const std::string& name) {
  Audio a = decode_sound(bytes, name, [&](const SoundHeader& h) {
    const int major = h.container;
    if (major != SF_FORMAT_WAV && major != SF_FORMAT_WAVEX && major != SF_FORMAT_RF64) {
      char hex[16];
      std::snprintf(hex, sizeof(hex), "0x%06x", static_cast<unsigned>(major));
      throw FormatError(name, 0, std::string("not a WAV file (libsndfile detected container ") + hex + ")");
    }
    if (h.channels < 1 || h.channels > 1024) {
      throw FormatError(name, 0, "unsupported channel count " + std::to_string(h.channels));
    }
    if (h.sample_rate <= 0)
      throw FormatError(name, 0, "invalid sample rate " + std::to_string(h.sample_rate));
    // Even 4-bit ADPCM needs half a byte per sample: more frames than that cannot be in the bytes.
    const auto limit = static_cast<int64_t>(bytes.size()) * 2 + 16;
    if (h.frames < 0 || h.frames > limit / h.channels) {
      throw FormatError(name, 0,
                        "header claims " + std::to_string(h.frames) + " frames of " +
                            std::to_string(h.channels) + " channels, more than " +
                            std::to_string(bytes.size()) + " bytes can hold");
    }
  });
  const int64_t frames = a.samples.size(1);
  // Float WAVs can hold anything; NaN/Inf would poison every feature computed downstream.
  const float* p = a.samples.data_ptr<float>();
  for (int64_t i = 0; i < a.samples.numel(); ++i) {
    if (!std::isfinite(p[i])) {
      throw FormatError(name, 0,
                        "sample " + std::to_string(i % std::max<int64_t>(frames, 1)) + " of channel " +
                            std::to_string(i / std::max<int64_t>(frames, 1)) + " is not finite");
    }
  }
  return a;
}

Audio read_wav(const std::string& path) {
  return parse_wav(read_file_bytes(path), path);
}

void write_wav(const std::string& path, const Audio& audio, WavEncoding enc) {
  namespace d = wav_detail;
  const torch::Tensor& s = audio.samples;
  if (!s.defined() || s.dim() != 2 || s.size(0) < 1 || !s.is_floating_point()) {
    throw DataError(path + ": audio samples must be a floating [C, N] tensor with C >= 1, got " +
                    (s.defined() ? c10::str(s.sizes(), " ", s.scalar_type()) : std::string("undefined")));
  }
  if (audio.sample_rate <= 0)
    throw DataError(path + ": invalid sample rate " + std::to_string(audio.sample_rate));
  torch::Tensor inter = s.detach().to(torch::kCPU, torch::kFloat32).t().contiguous();  // [N, C]
  if (!torch::isfinite(inter).all().item<bool>())
    throw DataError(path + ": audio samples contain NaN or Inf");
  if (enc != WavEncoding::kFloat32) inter = inter.clamp(-1.0, 1.0);
  SF_INFO info;
  std::memset(&info, 0, sizeof(info));
  info.samplerate = audio.sample_rate;
  info.channels = static_cast<int>(s.size(0));
  const int sub = enc == WavEncoding::kPcm16   ? SF_FORMAT_PCM_16
                  : enc == WavEncoding::kPcm24 ? SF_FORMAT_PCM_24
                                               : SF_FORMAT_FLOAT;
  info.format = SF_FORMAT_WAV | sub;
  SNDFILE* f = sf_open(path.c_str(), SFM_WRITE, &info);
  if (f == nullptr) throw DataError(path + ": cannot write WAV: libsndfile: " + sf_strerror(nullptr));
  d::SndCloser closer{f};
  const sf_count_t frames = inter.size(0);
  const sf_count_t put = frames > 0 ? sf_writef_float(f, inter.data_ptr<float>(), frames) : 0;
  if (put != frames) throw DataError(path + ": short WAV write: libsndfile: " + sf_strerror(f));
  closer.f = nullptr;
  if (sf_close(f) != 0) throw DataError(path + ": closing WAV failed: libsndfile: " + sf_strerror(nullptr));
}

}  // namespace phonemenet
