#pragma once
/// Internal to phonemenet/text (g2p.cpp, speech.cpp): the process-wide flite voice, its lock,
/// and utterances built from given phones. Not part of the public API; includes flite.
#include <flite/flite.h>

#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "phonemenet/text/g2p.h"

namespace phonemenet::flite_detail {

/// Flite is not thread-safe: hold this lock around every flite call.
std::mutex& flite_mutex();

/// The cmu_us_kal voice (usenglish + cmulex), registered on first use. Lock held.
cst_voice* voice();

struct UttDeleter {
  void operator()(cst_utterance* u) const { delete_utterance(u); }
};
using UttPtr = std::unique_ptr<cst_utterance, UttDeleter>;

/// One piece of a forced utterance: a word with its ARPAbet phones, or a pause (empty phones).
struct ForcedPiece {
  std::string word;                 ///< spoken word (only used for flite's POS / phrasing CARTs)
  std::vector<std::string> phones;  ///< ARPAbet with or without stress; empty = one pause
};

/// ARPAbet -> flite lexicon phone: "AH0" -> "ax0", "AE1" -> "ae1", "AE2" -> "ae1" (flite has
/// only stress 0/1), "AE" -> "ae0", "T" -> "t", "sil"/"spn" -> "pau".
std::string arpabet_to_flite(const std::string& phone);

/// Builds an utterance whose Segment relation is exactly the given pieces' phones in order
/// (pauses as "pau"), with Token/Word/Phrase/Syllable/SylStructure relations and intonation
/// accents, ready for cart_duration or for forced end times. Lock held. Throws DataError for
/// non-ARPAbet phones.
UttPtr build_forced_utterance(const std::vector<ForcedPiece>& pieces);

/// Runs flite's duration model on `u` (duration_stretch = `stretch`) and returns the segment
/// durations in seconds, in Segment order. Lock held.
std::vector<double> segment_durations(cst_utterance* u, double stretch);

/// A flite voice by name: "kal" (the G2P voice above), "kal16", "awb", "rms", "slt"; registered on
/// first use. Lock held. Throws ConfigError naming the known voices.
cst_voice* named_voice(const std::string& name);

/// `text` normalised for flite (see g2p.h: Unicode folding, punctuation); throws DataError for text
/// that is empty or has no pronounceable word.
std::string flite_text(const std::string& text);

/// The words and phones of an analysed (or synthesised) utterance, one duration per Segment item in
/// `seconds`, selected and timed from 0 per `options` (pauses, edge silences, fps). `text` names the
/// input in errors. Lock held.
G2pResult utterance_timing(cst_utterance* u, const std::vector<double>& seconds, const G2pOptions& options,
                           const std::string& text);

}  // namespace phonemenet::flite_detail
