// Speech input: libsndfile decoding (any container), mono mixdown, libsamplerate resampling and the
// reference processors' per-utterance normalisation.
#include "phonemenet/formats/audio_input.h"

#include <samplerate.h>
#include <stdlib.h>
#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <vector>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/process.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/wav.h"

namespace phonemenet {

std::string SpeechAudio::describe() const {
  std::string s;
  if (mixed_down && cancelled_channel >= 0)
    s += std::to_string(source_channels) + " channels cancel when mixed (opposite polarity): channel " +
         std::to_string(cancelled_channel + 1) + " used alone";
  else if (mixed_down)
    s += std::to_string(source_channels) + " channels mixed down to mono";
  if (resampled) {
    if (!s.empty()) s += ", ";
    s += std::to_string(source_rate) + " Hz resampled to " + std::to_string(sample_rate) + " Hz";
  }
  return s.empty() ? s : file + ": " + s;
}

torch::Tensor decode_audio(const std::string& bytes, const std::string& name, int* sample_rate) {
  check_wav_not_cut(bytes, name);
  Audio a = decode_sound(bytes, name, [&](const SoundHeader& h) {
    if (h.channels < 1 || h.channels > 64)
      throw FormatError(name, 0, "unsupported channel count " + std::to_string(h.channels));
    if (h.sample_rate <= 0)
      throw FormatError(name, 0, "invalid sample rate " + std::to_string(h.sample_rate));
    // Compressed formats (FLAC) may hold more frames than bytes; cap at one hour of audio.
    const int64_t limit = static_cast<int64_t>(h.sample_rate) * 3600;
    if (h.frames < 0 || h.frames > limit)
      throw FormatError(name, 0,
                        "header claims " + std::to_string(h.frames) + " frames (more than one hour at " +
                            std::to_string(h.sample_rate) + " Hz)");
  });
  if (!torch::isfinite(a.samples).all().item<bool>())
    throw FormatError(name, 0, "audio holds NaN or Inf samples");
  if (sample_rate != nullptr) *sample_rate = a.sample_rate;
  return a.samples;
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

bool needs_ffmpeg(const std::string& path) {
  std::string ext = to_lower(std::filesystem::path(path).extension().string());
  for (const char* e : {".mov", ".mp4", ".m4a", ".m4v", ".mkv", ".webm", ".avi", ".aac"})
    if (ext == e) return true;
  return false;
}

std::string ffmpeg_program() {
  const char* env = std::getenv("PHONEMENET_FFMPEG");
  return env != nullptr && *env != '\0' ? std::string(env) : std::string("/usr/bin/ffmpeg");
}

std::string ffmpeg_audio_wav(const std::string& path) {
  namespace fs = std::filesystem;
  if (!fs::is_regular_file(path)) throw DataError(path + ": no such file");
  const std::string ffmpeg = ffmpeg_program();
  if (::access(ffmpeg.c_str(), X_OK) != 0) {
    throw DataError(path + ": reading the audio of a " + fs::path(path).extension().string() +
                    " file needs the ffmpeg program, not found at " + ffmpeg +
                    " (install Debian's ffmpeg, or set PHONEMENET_FFMPEG to its path)");
  }
  const PrivateTempDir tmp("phonemenet-ffmpeg", path + ": ffmpeg's output");
  const std::string wav = tmp.path() + "/audio.wav", log = tmp.path() + "/ffmpeg.log";
  // The first audio stream, as it is (channels and rate kept: the caller converts and reports).
  const int rc = run_program({ffmpeg, "-nostdin", "-v", "error", "-i", path, "-map", "0:a:0", "-vn", "-c:a",
                              "pcm_f32le", "-f", "wav", "-y", wav},
                             log);
  std::string bytes, message;
  std::error_code ec;
  if (fs::exists(log, ec)) message = trim(read_file_bytes(log));
  if (rc == 0 && fs::exists(wav, ec)) bytes = read_file_bytes(wav);
  if (rc != 0 || bytes.empty()) {
    if (message.find("matches no streams") != std::string::npos) {
      throw NoAudioStream(path + ": the file has no audio stream");
    }
    const size_t nl = message.find('\n');
    throw DataError(path + ": ffmpeg could not read its audio (exit status " + std::to_string(rc) +
                    (message.empty() ? std::string(")") : "): " + message.substr(0, nl)));
  }
  return bytes;
}

SpeechAudio load_speech(const std::string& path, int rate, bool normalize) {
  SpeechAudio a;
  a.file = path;
  const std::string bytes = needs_ffmpeg(path) ? ffmpeg_audio_wav(path) : read_file_bytes(path);
  const torch::Tensor raw = decode_audio(bytes, path, &a.source_rate);
  a.source_channels = static_cast<int>(raw.size(0));
  a.source_frames = raw.size(1);
  a.mixed_down = a.source_channels > 1;
  torch::Tensor mono = mixdown_mono(raw);
  if (a.mixed_down) {
    // Channels in opposite polarity (a miswired or phase-inverted microphone) cancel in the mean:
    // the mix is then far quieter than its channels, and the loudest channel alone is the speech.
    const torch::Tensor channel_rms = raw.pow(2).mean(1).sqrt();
    const double loudest = channel_rms.max().item<double>(), mix = mono.pow(2).mean().sqrt().item<double>();
    if (loudest > 1e-4 && mix < 0.1 * loudest) {
      a.cancelled_channel = static_cast<int>(channel_rms.argmax().item<int64_t>());
      mono = raw[a.cancelled_channel].contiguous();
    }
  }
  a.resampled = a.source_rate != rate;
  mono = resample_audio(mono, a.source_rate, rate, path);
  a.sample_rate = rate;
  a.samples = normalize ? normalize_speech(mono) : mono;
  return a;
}

}  // namespace phonemenet
