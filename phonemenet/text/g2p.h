#pragma once
/// English text -> ARPAbet phones with stress and per-phone durations (Flite).
///
/// Flite (CMU, BSD-like licence) is called as a library: the usenglish text normaliser
/// (numbers "42" -> "forty two", abbreviations, punctuation -> phrase breaks), the CMU
/// lexicon with letter-to-sound rules for unknown words, and the cmu_us_kal voice's CART
/// duration model. Flite is not thread-safe; every call here takes one process-wide
/// mutex, so calls from several threads are safe but serialised.
///
/// Timing: durations come from flite's Segment relation "end" times (seconds), stretched
/// by 1 / speaking_rate. Frames: boundaries are rounded CUMULATIVELY
/// (frames_k = round(end_k*fps) - round(start_k*fps)), so sum(frames) ==
/// round(total_seconds * fps) exactly. A short phone may get 0 frames (a 40 ms phone at
/// 30 fps often does); that is expected and allowed.
///
/// Bad input (empty / whitespace-only text, no pronounceable word, unsupported characters
/// such as control characters or non-Latin letters) throws DataError naming the character
/// and its (0-based, in code points) position. Common Unicode punctuation is normalised
/// first: curly quotes -> ' ", en/em dashes -> a pause (","), ellipsis -> "...", "&" -> "and",
/// Unicode spaces -> space; Latin letters with accents are folded to ASCII ("café" -> "cafe").
/// Stress: flite's lexicon has primary stress and unstressed only, so secondary stress
/// (CMUdict "2") comes out as 1.
#include <cstdint>
#include <string>
#include <vector>

#include "phonemenet/formats/textgrid.h"

namespace phonemenet {

struct G2pOptions {
  double speaking_rate = 1.0;         ///< > 1 speaks faster (flite duration_stretch = 1/rate); > 0
  int fps = 30;                       ///< frame rate of `G2pResult::frames`; > 0
  bool pauses_at_punctuation = true;  ///< keep the "sil" flite inserts at , . ? ! ; : (false: drop
                                      ///< interior pauses, their time goes away)
  bool edge_silences = true;          ///< keep the leading/trailing "sil" of the utterance
};

struct G2pPhone {
  std::string phone;          ///< ARPAbet with stress ("AH0") or "sil"
  double start = 0, end = 0;  ///< seconds from the start of the utterance
  int word = -1;              ///< index into G2pResult::words; -1 for silence
};

struct G2pWord {
  std::string text;           ///< the spoken word after normalisation, lower case ("forty");
                              ///< a symbol keeps its character ("#", spoken "hash")
  double start = 0, end = 0;  ///< seconds
  int first_phone = 0, num_phones = 0;
  std::string token;  ///< the input token it came from ("42"), punctuation stripped
};

struct G2pResult {
  std::vector<G2pWord> words;
  std::vector<G2pPhone> phones;  ///< contiguous: phones[i].end == phones[i+1].start, first starts at 0
  std::vector<int64_t> frames;   ///< per phone at fps; each >= 0; sum == round(total_seconds * fps)
  double total_seconds = 0;      ///< == phones.back().end
  int fps = 30;                  ///< the fps `frames` was computed for

  /// Phone symbols only ("HH", "AH0", ..., "sil").
  std::vector<std::string> phone_symbols() const;
};

/// Normalise, look up and time `text` (UTF-8). Throws DataError for bad input (see above)
/// and ConfigError for bad options (speaking_rate <= 0 or not finite, fps <= 0).
G2pResult text_to_phones(const std::string& text, const G2pOptions& options = {});

/// Seconds per phone -> frames per phone by rounding cumulative boundaries:
/// c_k = sum_{j<=k} seconds_j, frames_k = round(c_k*fps) - round(c_{k-1}*fps).
/// Sum == round(sum(seconds) * fps). Throws DataError for a negative or non-finite duration,
/// ConfigError for fps <= 0.
std::vector<int64_t> durations_to_frames(const std::vector<double>& seconds, int fps);

/// The TextGrid of a timing in the layout MFA writes: a "words" tier (word labels, "" for the gaps)
/// and a "phones" tier (ARPAbet with stress, "" for silence), both spanning [0, total_seconds];
/// zero-length words and phones have no interval (their neighbours meet). Written by `synthesize`
/// beside its exports and by `phonemenet align`.
TextGrid timing_textgrid(const G2pResult& timing);

/// One word (letters and apostrophes, any case) -> stressed ARPAbet from the CMU lexicon,
/// letter-to-sound rules for unknown words ("cat" -> K AE1 T). Throws DataError for an
/// empty word or one with characters other than letters, apostrophes and hyphens.
std::vector<std::string> word_to_phones(const std::string& word);

/// Flite's duration model applied to a given phone sequence (ARPAbet with or without
/// stress, "sil" allowed), in seconds, one per phone, at speaking rate 1. The sequence is
/// treated as one word (one phrase); vowel stress drives the syllable stress feature.
/// Throws DataError naming a phone that is not ARPAbet.
std::vector<double> relative_phone_durations(const std::vector<std::string>& phones);

}  // namespace phonemenet
