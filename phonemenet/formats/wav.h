#pragma once
/// WAV audio through libsndfile: mono or multi-channel, PCM 8/16/24/32 bit or float.
/// No resampling: the sample rate is reported as stored.
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <string>

namespace phonemenet {

/// Decoded audio.
struct Audio {
  /// samples [C, N] float32 in [-1, 1] (C channels, N frames).
  torch::Tensor samples;
  /// Frames per second (Hz).
  int sample_rate = 0;
};

/// Sample encoding used when writing.
enum class WavEncoding { kPcm16, kFloat32, kPcm24 };

/// What libsndfile reports of encoded audio before any sample is decoded.
struct SoundHeader {
  int container = 0;  ///< libsndfile's major format (SF_FORMAT_TYPEMASK bits: WAV, FLAC, ...)
  int channels = 0;
  int sample_rate = 0;
  int64_t frames = 0;
};

/// Decodes audio bytes in any container libsndfile reads (sf_open_virtual over the buffer):
/// samples [C, N] float32. `check` sees the header before anything is decoded and throws to
/// refuse it (container, channel count, frame limits: each caller's own policy). FormatError
/// naming `name` when libsndfile cannot open the bytes or delivers fewer frames than its header
/// promises. Samples are not checked for NaN/Inf here.
Audio decode_sound(const std::string& bytes, const std::string& name,
                   const std::function<void(const SoundHeader&)>& check);

/// Decodes WAV bytes (any WAV subformat libsndfile reads). Throws FormatError naming
/// `name` and libsndfile's message when the bytes are not readable audio.
Audio parse_wav(const std::string& bytes, const std::string& name);

/// Reads a WAV file.
Audio read_wav(const std::string& path);

/// A RIFF/WAVE file whose data chunk promises more bytes than the file holds was cut (a copy or a
/// download that stopped): libsndfile reads what is there without a word, and an aligner would then
/// place the missing words in the audio that is left. FormatError naming `name`, the chunk's offset
/// and both lengths. Recorders that stream write 0 or 0xFFFFFFFF ("unknown") as the size: those pass,
/// and so does anything that is not RIFF/WAVE.
void check_wav_not_cut(const std::string& bytes, const std::string& name);

/// Writes `audio` (samples [C, N], clipped to [-1, 1] for PCM) as WAV. Throws DataError
/// on bad shape/sample rate or naming the path and libsndfile's message on failure.
void write_wav(const std::string& path, const Audio& audio, WavEncoding enc = WavEncoding::kPcm16);

}  // namespace phonemenet
