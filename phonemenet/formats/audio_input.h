#pragma once
/// Speech input for the audio-driven baselines (FaceFormer, CodeTalker): any file libsndfile reads
/// (WAV, FLAC, OGG), mixed down to mono, resampled to the model rate with libsamplerate (sinc, medium
/// quality) and normalised per utterance the way the reference processors do (Wav2Vec2Processor:
/// zero mean, unit variance, (x − mean) / sqrt(var + 1e-7)).
///
///   SpeechAudio a = load_speech("take.wav");           // 16 kHz mono, normalised
///   if (a.mixed_down || a.resampled) log(a.describe());   // what was converted is reported
#include <torch/types.h>

#include <cstdint>
#include <string>

namespace phonemenet {

/// The rate every audio front end runs at.
constexpr int kSpeechSampleRate = 16000;

struct SpeechAudio {
  torch::Tensor samples;      ///< [N] float32 mono at `sample_rate` (normalised when asked for)
  int sample_rate = 0;        ///< rate of `samples` (kSpeechSampleRate after load_speech)
  int source_rate = 0;        ///< rate of the file
  int source_channels = 0;    ///< channels of the file
  int64_t source_frames = 0;  ///< sample frames of the file (per channel)
  bool mixed_down = false;    ///< the file had more than one channel (averaged)
  bool resampled = false;     ///< source_rate != sample_rate
  std::string file;
  /// Seconds of audio (source_frames / source_rate).
  double seconds() const { return source_rate > 0 ? static_cast<double>(source_frames) / source_rate : 0.0; }
  /// "file: 2 channels mixed down to mono, 44100 Hz resampled to 16000 Hz" ("" when nothing was done).
  std::string describe() const;
};

/// Decodes any container libsndfile reads from bytes (`name` in messages) into samples [C, N] float32
/// and its rate. Throws FormatError naming `name` and libsndfile's message for unreadable bytes,
/// non-finite samples or a bad header.
torch::Tensor decode_audio(const std::string& bytes, const std::string& name, int* sample_rate);

/// Mean over channels: [C, N] → [N].
torch::Tensor mixdown_mono(const torch::Tensor& samples);

/// Band-limited resampling of mono samples [N] float32 from `from_rate` to `to_rate` with
/// libsamplerate (SRC_SINC_MEDIUM_QUALITY); output length round(N · to / from). The input is
/// returned unchanged when the rates agree. Throws DataError naming `name` for bad rates or a
/// libsamplerate failure.
torch::Tensor resample_audio(const torch::Tensor& mono, int from_rate, int to_rate,
                             const std::string& name = "<audio>");

/// Per-utterance normalisation of the reference processors: (x − mean) / sqrt(var + 1e-7), var the
/// biased variance over all N samples. x [N] float32.
torch::Tensor normalize_speech(const torch::Tensor& mono);

/// Reads `path`, mixes down, resamples to `rate` and (when `normalize`) normalises. Throws
/// FormatError / DataError naming the file.
SpeechAudio load_speech(const std::string& path, int rate = kSpeechSampleRate, bool normalize = true);

}  // namespace phonemenet
