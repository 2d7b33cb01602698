#pragma once
/// The speech of every corpus chunk, for the audio-driven baselines (FaceFormer, CodeTalker).
///
/// Where the audio is: the utterance's motion file with the extension .wav (else .flac) — the
/// synthetic corpus writes subjects/<subject>/<utt>.wav; meshes: <utt>.wav beside the <utt> folder or
/// .npy; vocaset: DIR/wav/<subject>_<sentence>.wav (the reference layout). Each file is read with
/// libsndfile, mixed down to mono, resampled to 16 kHz and normalised per utterance
/// (formats/audio_input.h); every conversion is reported in ChunkAudio::conversions.
///
/// A chunk covering frames [start, end) of its utterance gets samples [round(start·16000/fps),
/// round(end·16000/fps)) of the utterance's audio (zero-padded past the end of the file), so the
/// chunks of an utterance concatenate to its audio.
///
/// Bad input: an utterance without an audio file (or whose .mov has no audio stream), or a segment of a take
/// split at a tracking gap
/// ("<utt>#k", whose time offset in the take is not kept), is listed in `missing` and its chunks have
/// no audio (the caller skips them with a count). Audio whose length disagrees with the motion by more
/// than `tolerance_frames` frames is a DataError naming every such utterance and both lengths.
#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "datasets/corpus.h"

namespace phonemenet {

struct ChunkAudio {
  /// Per PreparedCorpus::samples index: [A] float32 at `sample_rate`, or undefined (no audio).
  std::vector<torch::Tensor> samples;
  std::vector<CorpusProblem> missing;    ///< utterances without usable audio, and why
  std::vector<std::string> conversions;  ///< "file: 2 channels mixed down..., 44100 Hz resampled..."
  int64_t utterances = 0;                ///< utterances with audio
  int sample_rate = 16000;
};

/// The audio file of one utterance ("" when none exists): UtteranceFiles::audio when the layout named
/// one (a Live Link Face take's .mov, read through ffmpeg), else the candidates above.
std::string utterance_audio_file(const CorpusIndex& index, const UtteranceFiles& files);

/// Audio of the chunks of `splits` (other samples stay undefined). Throws DataError for the length
/// mismatches described above.
ChunkAudio load_chunk_audio(const PreparedCorpus& corpus, const DataConfig& data,
                            const std::vector<Split>& splits, int64_t tolerance_frames);

/// First frame of every sample within its utterance (chunks of an utterance are consecutive).
std::vector<int64_t> chunk_start_frames(const PreparedCorpus& corpus);

}  // namespace phonemenet
