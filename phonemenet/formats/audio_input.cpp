// Speech input: libsndfile decoding (any container), mono mixdown, libsamplerate resampling and the
// reference processors' per-utterance normalisation.
#include "phonemenet/formats/audio_input.h"

#include <samplerate.h>
#include <sndfile.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <vector>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"

namespace phonemenet {
namespace audio_input_detail {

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
  const sf_count_t target = base + offset;
  if (target < 0) return -1;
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

}  // namespace audio_input_detail

std::string SpeechAudio::describe() const {
  std::string s;
  if (mixed_down) s += std::to_string(source_channels) + " channels mixed down to mono";
  if (resampled) {
    if (!s.empty()) s += ", ";
    s += std::to_string(source_rate) + " Hz resampled to " + std::to_string(sample_rate) + " Hz";
  }
  return s.empty() ? s : file + ": " + s;
}

torch::Tensor decode_audio(const std::string& bytes, const std::string& name, int* sample_rate) {
  namespace d = audio_input_detail;
  SF_VIRTUAL_IO vio{d::vio_len, d::vio_seek, d::vio_read, d::vio_write, d::vio_tell};
  d::Buffer buf{&bytes, 0};
  SF_INFO info;
  std::memset(&info, 0, sizeof(info));
  SNDFILE* f = sf_open_virtual(&vio, SFM_READ, &info, &buf);
  if (f == nullptr)
    throw FormatError(name, 0, std::string("not readable audio: libsndfile: ") + sf_strerror(nullptr));
  struct Closer {
    SNDFILE* f;
    ~Closer() { sf_close(f); }
  } closer{f};
  if (info.channels < 1 || info.channels > 64)
    throw FormatError(name, 0, "unsupported channel count " + std::to_string(info.channels));
  if (info.samplerate <= 0)
    throw FormatError(name, 0, "invalid sample rate " + std::to_string(info.samplerate));
  // Compressed formats (FLAC) may hold more frames than bytes; cap at one hour of audio.
  const sf_count_t limit = static_cast<sf_count_t>(info.samplerate) * 3600;
  if (info.frames < 0 || info.frames > limit)
    throw FormatError(name, 0,
                      "header claims " + std::to_string(info.frames) + " frames (more than one hour at " +
                          std::to_string(info.samplerate) + " Hz)");
  const int64_t frames = info.frames, channels = info.channels;
  std::vector<float> inter(static_cast<size_t>(frames * channels));
  const sf_count_t got = frames > 0 ? sf_readf_float(f, inter.data(), frames) : 0;
  if (got != frames)
    throw FormatError(name, 0,
                      "truncated audio: header promises " + std::to_string(frames) + " frames, read " +
                          std::to_string(got) + " (libsndfile: " + sf_strerror(f) + ")");
  torch::Tensor out = torch::empty({channels, frames}, torch::kFloat32);
  out.copy_(torch::from_blob(inter.data(), {frames, channels}, torch::kFloat32).t());
  if (!torch::isfinite(out).all().item<bool>()) throw FormatError(name, 0, "audio holds NaN or Inf samples");
  if (sample_rate != nullptr) *sample_rate = info.samplerate;
  return out;
}

torch::Tensor mixdown_mono(const torch::Tensor& samples) {
  TORCH_CHECK(samples.dim() == 2 && samples.size(0) >= 1, "mixdown_mono expects [C, N], got ",
              samples.sizes());
  return samples.size(0) == 1 ? samples[0].contiguous() : samples.mean(0).contiguous();
}

torch::Tensor resample_audio(const torch::Tensor& mono, int from_rate, int to_rate, const std::string& name) {
  TORCH_CHECK(mono.dim() == 1, "resample_audio expects [N], got ", mono.sizes());
  if (from_rate <= 0 || to_rate <= 0)
    throw DataError(name + ": cannot resample from " + std::to_string(from_rate) + " Hz to " +
                    std::to_string(to_rate) + " Hz");
  torch::Tensor in = mono.to(torch::kCPU, torch::kFloat32).contiguous();
  if (from_rate == to_rate) return in;
  const int64_t n = in.size(0);
  const double ratio = static_cast<double>(to_rate) / from_rate;
  const auto out_n = static_cast<int64_t>(std::llround(static_cast<double>(n) * ratio));
  if (n == 0 || out_n == 0) return torch::zeros({out_n}, torch::kFloat32);
  // One-shot conversion with generous room; libsamplerate's filter delay is compensated by
  // src_simple (it flushes the end), so output sample j sits at input time j / to_rate.
  std::vector<float> out(static_cast<size_t>(out_n + 64));
  SRC_DATA data;
  std::memset(&data, 0, sizeof(data));
  data.data_in = in.data_ptr<float>();
  data.input_frames = static_cast<long>(n);
  data.data_out = out.data();
  data.output_frames = static_cast<long>(out.size());
  data.src_ratio = ratio;
  const int err = src_simple(&data, SRC_SINC_MEDIUM_QUALITY, 1);
  if (err != 0)
    throw DataError(name + ": libsamplerate: " + src_strerror(err) + " (" + std::to_string(from_rate) +
                    " Hz -> " + std::to_string(to_rate) + " Hz)");
  torch::Tensor res = torch::zeros({out_n}, torch::kFloat32);
  const int64_t got = std::min<int64_t>(out_n, data.output_frames_gen);
  if (got > 0) std::memcpy(res.data_ptr<float>(), out.data(), static_cast<size_t>(got) * sizeof(float));
  return res;
}

torch::Tensor normalize_speech(const torch::Tensor& mono) {
  TORCH_CHECK(mono.dim() == 1, "normalize_speech expects [N], got ", mono.sizes());
  if (mono.numel() == 0) return mono;
  const torch::Tensor x = mono.to(torch::kFloat64);
  const torch::Tensor mean = x.mean();
  const torch::Tensor var = (x - mean).pow(2).mean();
  return ((x - mean) / torch::sqrt(var + 1e-7)).to(torch::kFloat32);
}

SpeechAudio load_speech(const std::string& path, int rate, bool normalize) {
  SpeechAudio a;
  a.file = path;
  const torch::Tensor raw = decode_audio(read_file_bytes(path), path, &a.source_rate);
  a.source_channels = static_cast<int>(raw.size(0));
  a.source_frames = raw.size(1);
  a.mixed_down = a.source_channels > 1;
  torch::Tensor mono = mixdown_mono(raw);
  a.resampled = a.source_rate != rate;
  mono = resample_audio(mono, a.source_rate, rate, path);
  a.sample_rate = rate;
  a.samples = normalize ? normalize_speech(mono) : mono;
  return a;
}

}  // namespace phonemenet
