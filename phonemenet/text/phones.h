#pragma once
/// ARPAbet phone inventory and mapping helpers.
///
/// Phones are CMU ARPAbet in upper case: 39 base phones (15 vowels, 24 consonants).
/// Vowels carry a stress digit when stressed forms are used: 0 = unstressed,
/// 1 = primary, 2 = secondary ("AH0", "IY1"); consonants never do. Silence is the
/// single symbol `kSilence` ("sil"); `kSpokenNoise` ("spn") marks noise / out-of-
/// vocabulary speech as MFA writes it.
#include <string>
#include <vector>

namespace phonemenet {

/// The silence symbol used in every phone sequence of the project.
inline const std::string kSilence = "sil";
/// MFA's spoken-noise / OOV phone.
inline const std::string kSpokenNoise = "spn";

/// The 39 ARPAbet base phones (no stress), alphabetical: AA AE AH AO AW AY B CH D DH EH
/// ER EY F G HH IH IY JH K L M N NG OW OY P R S SH T TH UH UW V W Y Z ZH.
const std::vector<std::string>& arpabet_phones();

/// The 15 vowels (AA AE AH AO AW AY EH ER EY IH IY OW OY UH UW).
const std::vector<std::string>& arpabet_vowels();

/// "AH0" -> "AH"; phones without a trailing digit (and "sil") are returned unchanged.
std::string strip_stress(const std::string& phone);

/// The stress digit of a vowel (0, 1, 2), or -1 when the phone has none.
int stress_of(const std::string& phone);

/// "AH" + 1 -> "AH1". Throws DataError unless `base` is a vowel and stress is 0..2.
std::string with_stress(const std::string& base, int stress);

/// True for the 15 vowels, with or without a stress digit ("AH", "AH0", "ER1").
bool is_vowel(const std::string& phone);

/// True for "sil" and "spn" (also "sp" and "" as aligners write them).
bool is_silence_phone(const std::string& phone);

/// True when `phone` is a valid stressed-or-unstressed ARPAbet phone or "sil"/"spn":
/// base phone in the inventory, vowels with an optional digit 0..2, consonants without.
bool is_arpabet(const std::string& phone);

/// Flite / CMU lexicon phone to ARPAbet. Flite writes lower case, marks stress with a
/// digit on vowels ("ae1", "ax0") or not at all, and uses "ax" for unstressed AH and
/// "pau" for pauses:
///   flite_to_arpabet("ax") == "AH0", flite_to_arpabet("ae1") == "AE1",
///   flite_to_arpabet("pau") == "sil", flite_to_arpabet("t") == "T".
/// A vowel without a digit takes `stress` (default 0; flite's syllable "stress" feature
/// is 0/1). Throws DataError naming the phone when it is not a flite phone.
std::string flite_to_arpabet(const std::string& flite_phone, int stress = -1);

/// One IPA phone as MFA's `english_mfa` model writes it ("ɑ", "tʲ", "ɹ", "aj", "ɚ", "ə",
/// "ʔ", "ɾ", "n̩", "ɑː", ...) to one or more ARPAbet phones ("ɚ" -> {"ER0"},
/// "n̩" -> {"AH0", "N"}, "ʔ" -> {"T"}, "ɑ" -> {"AA1"}). IPA labels carry no stress: reduced
/// vowels (ə ɐ ɚ ɨ) get 0, full vowels 1. Silence labels ("", "sil", "sp", "<eps>") map to
/// {"sil"}, "spn" to {"spn"}. The table is the embedded data file
/// phonemenet/text/symbols/ipa_to_arpabet.tsv. When the exact label is not in the table,
/// length marks (ː ˑ), tie bars and secondary articulations (ʰ ʲ ʷ ˠ, combining diacritics
/// except the syllabic mark) are removed and the lookup retried. Throws DataError naming
/// the phone (prefixed by `where`, e.g. "take.TextGrid:42", when given) otherwise.
std::vector<std::string> ipa_to_arpabet(const std::string& ipa, const std::string& where = "");

}  // namespace phonemenet
