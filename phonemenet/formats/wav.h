#pragma once
/// WAV audio through libsndfile: mono or multi-channel, PCM 8/16/24/32 bit or float.
/// No resampling: the sample rate is reported as stored.
#include <torch/types.h>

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

/// Decodes WAV bytes (any WAV subformat libsndfile reads). Throws FormatError naming
/// `name` and libsndfile's message when the bytes are not readable audio.
Audio parse_wav(const std::string& bytes, const std::string& name);

/// Reads a WAV file.
Audio read_wav(const std::string& path);

/// Writes `audio` (samples [C, N], clipped to [-1, 1] for PCM) as WAV. Throws DataError
/// on bad shape/sample rate or naming the path and libsndfile's message on failure.
void write_wav(const std::string& path, const Audio& audio, WavEncoding enc = WavEncoding::kPcm16);

}  // namespace phonemenet
