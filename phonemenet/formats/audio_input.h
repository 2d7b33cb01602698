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

#include "phonemenet/core/errors.h"

namespace phonemenet {

/// The rate every audio front end runs at.
constexpr int kSpeechSampleRate = 16000;

struct SpeechAudio {
  torch::Tensor samples;       ///< [N] float32 mono at `sample_rate` (normalised when asked for)
  int sample_rate = 0;         ///< rate of `samples` (kSpeechSampleRate after load_speech)
  int source_rate = 0;         ///< rate of the file
  int source_channels = 0;     ///< channels of the file
  int64_t source_frames = 0;   ///< sample frames of the file (per channel)
  bool mixed_down = false;     ///< the file had more than one channel (averaged)
  int cancelled_channel = -1;  ///< >= 0: the channels cancelled when averaged; this one was used alone
  bool resampled = false;      ///< source_rate != sample_rate
  std::string file;
  /// Seconds of audio (source_frames / source_rate).
  double seconds() const { return source_rate > 0 ? static_cast<double>(source_frames) / source_rate : 0.0; }
  /// "file: 2 channels mixed down to mono, 44100 Hz resampled to 16000 Hz" ("" when nothing was done).
  std::string describe() const;
};

/// Decodes any container libsndfile reads from bytes (`name` in messages) into samples [C, N] float32
/// and its rate. Throws FormatError naming `name` and libsndfile's message for unreadable bytes,
/// non-finite samples or a bad header, and for a WAV whose data chunk promises more bytes than the
/// file holds (a cut file; libsndfile alone would read the half that is there).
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

/// A video or AAC container whose audio comes through the ffmpeg program (.mov, .mp4, .m4a, .m4v,
/// .mkv, .webm, .avi, .aac, by extension; Live Link Face records its takes as .mov).
bool needs_ffmpeg(const std::string& path);

/// The media file has no audio stream (a Live Link Face take recorded without the microphone).
class NoAudioStream : public DataError {
 public:
  using DataError::DataError;
};

/// The first audio stream of `path` as WAV bytes (float32, the stream's channels and rate), decoded
/// by `ffmpeg -map 0:a:0` into a temporary folder that is removed. The program is /usr/bin/ffmpeg
/// (Debian's ffmpeg) or $PHONEMENET_FFMPEG. Throws NoAudioStream, or DataError naming the file and
/// ffmpeg's first message line (or the missing program).
std::string ffmpeg_audio_wav(const std::string& path);

/// Reads `path` (libsndfile; needs_ffmpeg() files through ffmpeg_audio_wav), mixes down (channels
/// that cancel when averaged, more than 20 dB below the loudest one, are not averaged: the loudest
/// channel is used and cancelled_channel says so), resamples
/// to `rate` and (when `normalize`) normalises. Throws FormatError / DataError naming the file.
SpeechAudio load_speech(const std::string& path, int rate = kSpeechSampleRate, bool normalize = true);

}  // namespace phonemenet
