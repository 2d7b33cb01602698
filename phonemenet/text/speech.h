#pragma once
/// A flite voice (cmu_us_kal, diphone) speaking a G2P result with the given phone timing,
/// so a synthetic corpus can write a WAV whose timing matches its alignment.
#include "phonemenet/formats/wav.h"
#include "phonemenet/text/g2p.h"

namespace phonemenet {

/// Waveform of `timing` (phones with start/end seconds, e.g. from text_to_phones, possibly
/// edited or read from an alignment): Audio{samples [1, N] float32 in [-1, 1], sample_rate
/// 16000}, N == round(timing.total_seconds * 16000). Each phone's segment end time is forced
/// into flite's Segment relation before pitch and waveform synthesis, so the audio follows the
/// given boundaries. Details: kal is an 8 kHz diphone voice, resampled to 16 kHz (band-limited
/// polyphase sinc); a 50 ms pause is added inside flite at both edges and cut off again;
/// phones shorter than 4 ms (e.g. zero-length ones) are lengthened to 4 ms, borrowing from the
/// following phones, so boundaries right after them may shift by a few ms; flite knows stress
/// 0/1 only (ARPAbet 2 is spoken as 1). Words are grouped by G2pPhone::word; every silence
/// phone ("sil", "spn", word -1) becomes a pause. Thread-safe (serialised with the G2P lock).
/// Throws DataError for an empty timing, non-contiguous / decreasing times (phones must cover
/// [0, total] without gaps) or non-ARPAbet phones.
Audio synthesize_speech(const G2pResult& timing);

/// The flite voices Debian ships (flite1-dev): "kal" (8 kHz diphone, the G2P voice), "kal16"
/// (16 kHz diphone), "awb" (Scottish male), "rms" (US male), "slt" (US female) (clustergen).
const std::vector<std::string>& flite_voices();

/// Speech and its true timing: what `voice` says for `text` with flite's own durations.
struct SpokenText {
  Audio audio;       ///< samples [1, N] float32 at 16000 Hz, N == round(timing.total_seconds · 16000)
  G2pResult timing;  ///< words and phones as the voice spoke them (flite's Segment end times), 30 fps
  std::string voice;
};

/// `text` (UTF-8, normalised as text_to_phones does) spoken by flite `voice` (flite_voices()) with
/// its own duration model, `stretch` × slower (flite's duration_stretch; > 0). Edge and
/// punctuation pauses are kept. The voices share the lexicon, so their phone sequences agree
/// except where a voice's post-lexical rules differ. Throws ConfigError for an unknown voice or a
/// bad stretch, DataError for bad text (g2p.h) or a synthesis failure.
SpokenText speak_text(const std::string& text, const std::string& voice, double stretch = 1.0);

}  // namespace phonemenet
