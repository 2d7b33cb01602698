#pragma once
/// Sound output (`phonemenet stream --play`): mono float clips played on an ALSA device (the sound
/// card, or PulseAudio/PipeWire through ALSA's `default`), each clip starting at a given moment of
/// the steady clock, so that its first sample is heard when the caller's first frame goes out.
///
///   SoundPlayer p("default", 16000);           // DataError when the device cannot be opened
///   p.play_at(samples, slot_of_first_frame);   // queued; a background thread writes it
///   const SoundStats s = p.finish();           // waits until every clip has been handed to the device
///
/// Between clips the player writes silence, keeping no more than about two periods (≈ 20 ms) in
/// the device's buffer, so a clip queued at its start can still begin on time to within that. When
/// a clip is queued too late for its first samples (they would be heard after their moment), those
/// samples are dropped and counted (SoundStats::late_samples): the speech stays in sync with the
/// frames rather than drifting behind them. Built without ALSA (libasound2-dev missing at build
/// time), SoundPlayer throws ConfigError and available() is false.
#include <chrono>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace phonemenet {

struct SoundStats {
  std::string device;
  int64_t sample_rate = 0;
  int64_t clips = 0;             ///< clips queued
  int64_t samples_queued = 0;    ///< samples of every clip
  int64_t samples_played = 0;    ///< handed to the device (queued − late)
  int64_t late_samples = 0;      ///< dropped from clip starts queued after their moment
  int64_t max_late_samples = 0;  ///< the most dropped from one clip
  int64_t underruns = 0;         ///< the device ran dry (recovered; a gap was heard)
  int64_t silence_samples = 0;   ///< silence written between clips
};

/// Samples from the moment the next written sample will be heard (`heard_at`) to `start`: > 0, the
/// silence to write first; < 0, the samples of the clip that are already late (to drop).
int64_t samples_until(std::chrono::steady_clock::time_point start,
                      std::chrono::steady_clock::time_point heard_at, int64_t sample_rate);

class SoundPlayer {
 public:
  /// Opens ALSA PCM `device` ("default", "hw:0", "null", ...) for mono 16-bit output at `sample_rate`.
  SoundPlayer(const std::string& device, int64_t sample_rate);
  ~SoundPlayer();
  SoundPlayer(const SoundPlayer&) = delete;
  SoundPlayer& operator=(const SoundPlayer&) = delete;

  /// Queues a clip whose sample 0 should be heard at `start` (clips play in the order queued).
  void play_at(std::vector<float> samples, std::chrono::steady_clock::time_point start);
  /// Waits for every queued clip, drains the device and returns the counts. DataError when the
  /// device failed while playing (the message names it and ALSA's reason).
  SoundStats finish();

  /// Whether this build has sound output.
  static bool available();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace phonemenet
