// ARPAbet inventory, flite / IPA mapping and symbol-table tokenizers.
#include "phonemenet/text/phones.h"

#include <algorithm>
#include <cctype>
#include <map>
#include <utility>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/resources.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/text/tokenizer.h"

namespace phonemenet {

namespace phones_detail {

const char* const kIpaTable = "phonemenet/text/symbols/ipa_to_arpabet.tsv";

bool in_list(const std::vector<std::string>& list, const std::string& s) {
  return std::find(list.begin(), list.end(), s) != list.end();
}

// UTF-8 decode / encode of well-formed text (labels come from our own parsers); malformed
// bytes decode as U+FFFD so the lookup fails with a clear message.
std::vector<char32_t> utf8_decode(const std::string& s) {
  std::vector<char32_t> out;
  for (size_t i = 0; i < s.size();) {
    const auto c = static_cast<unsigned char>(s[i]);
    int n = c < 0x80 ? 1 : (c >> 5) == 6 ? 2 : (c >> 4) == 14 ? 3 : (c >> 3) == 30 ? 4 : 0;
    if (n == 0 || i + n > s.size()) {
      out.push_back(0xFFFD);
      ++i;
      continue;
    }
    char32_t cp = n == 1 ? c : n == 2 ? (c & 0x1F) : n == 3 ? (c & 0x0F) : (c & 0x07);
    for (int k = 1; k < n; ++k) cp = (cp << 6) | (static_cast<unsigned char>(s[i + k]) & 0x3F);
    out.push_back(cp);
    i += n;
  }
  return out;
}

// Length marks, tie bars, secondary articulation letters and combining diacritics other than
// the syllabic marks (U+0329, U+030D).
bool is_ipa_modifier(char32_t cp) {
  if (cp == 0x02D0 || cp == 0x02D1 || cp == 0x02B0 || cp == 0x02B2 || cp == 0x02B7 || cp == 0x02E0 ||
      cp == 0x02E4 || cp == 0x02BC)
    return true;
  if (cp >= 0x0300 && cp <= 0x036F) return cp != 0x0329 && cp != 0x030D;
  return false;
}

using IpaMap = std::map<std::string, std::vector<std::string>>;

IpaMap load_ipa_table() {
  IpaMap map;
  const auto lines = split_lines(resource(kIpaTable));
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string& line = lines[i];
    const auto lineno = static_cast<int64_t>(i + 1);
    if (trim(line).empty() || line[0] == '#') continue;
    const size_t tab = line.find('\t');
    if (tab == std::string::npos || tab == 0) {
      throw FormatError(kIpaTable, lineno, "expected 'IPA<TAB>ARPAbet...', got " + quote(line));
    }
    const std::string ipa = line.substr(0, tab);
    std::vector<std::string> arpa;
    std::string rest = line.substr(tab + 1), tok;
    for (size_t p = 0; p <= rest.size(); ++p) {
      if (p == rest.size() || rest[p] == ' ') {
        if (!tok.empty()) arpa.push_back(tok);
        tok.clear();
      } else {
        tok += rest[p];
      }
    }
    if (arpa.empty()) throw FormatError(kIpaTable, lineno, "no ARPAbet phones for " + quote(ipa));
    for (const auto& a : arpa) {
      if (!is_arpabet(a)) {
        throw FormatError(kIpaTable, lineno, quote(a) + " is not an ARPAbet phone");
      }
    }
    if (!map.emplace(ipa, arpa).second) {
      throw FormatError(kIpaTable, lineno, "duplicate IPA phone " + quote(ipa));
    }
  }
  return map;
}

const IpaMap& ipa_table() {
  static const IpaMap map = load_ipa_table();
  return map;
}

}  // namespace phones_detail

const std::vector<std::string>& arpabet_phones() {
  static const std::vector<std::string> phones = {"AA", "AE", "AH", "AO", "AW", "AY", "B",  "CH", "D",  "DH",
                                                  "EH", "ER", "EY", "F",  "G",  "HH", "IH", "IY", "JH", "K",
                                                  "L",  "M",  "N",  "NG", "OW", "OY", "P",  "R",  "S",  "SH",
                                                  "T",  "TH", "UH", "UW", "V",  "W",  "Y",  "Z",  "ZH"};
  return phones;
}

const std::vector<std::string>& arpabet_vowels() {
  static const std::vector<std::string> vowels = {"AA", "AE", "AH", "AO", "AW", "AY", "EH", "ER",
                                                  "EY", "IH", "IY", "OW", "OY", "UH", "UW"};
  return vowels;
}

std::string strip_stress(const std::string& phone) {
  if (phone.size() >= 2 && phone.back() >= '0' && phone.back() <= '2' &&
      std::isalpha(static_cast<unsigned char>(phone[phone.size() - 2]))) {
    return phone.substr(0, phone.size() - 1);
  }
  return phone;
}

int stress_of(const std::string& phone) {
  if (!is_vowel(phone) || phone.empty()) return -1;
  const char c = phone.back();
  return (c >= '0' && c <= '2') ? c - '0' : -1;
}

std::string with_stress(const std::string& base, int stress) {
  if (!phones_detail::in_list(arpabet_vowels(), base) || stress < 0 || stress > 2) {
    throw DataError("with_stress: " + quote(base) + " with stress " + std::to_string(stress) +
                    ": need one of the 15 ARPAbet vowels and stress 0, 1 or 2");
  }
  return base + static_cast<char>('0' + stress);
}

bool is_vowel(const std::string& phone) {
  return phones_detail::in_list(arpabet_vowels(), strip_stress(phone));
}

bool is_silence_phone(const std::string& phone) {
  const std::string p = to_lower(trim(phone));
  return p.empty() || p == "sil" || p == "sp" || p == "spn" || p == "<eps>";
}

bool is_arpabet(const std::string& phone) {
  if (phone == kSilence || phone == kSpokenNoise) return true;
  const std::string base = strip_stress(phone);
  if (!phones_detail::in_list(arpabet_phones(), base)) return false;
  return base == phone || phones_detail::in_list(arpabet_vowels(), base);
}

std::string flite_to_arpabet(const std::string& flite_phone, int stress) {
  const std::string p = to_lower(flite_phone);
  if (p == "pau" || p == "h#" || p == "brth") return kSilence;
  std::string base = p;
  int digit = -1;
  if (!base.empty() && base.back() >= '0' && base.back() <= '2') {
    digit = base.back() - '0';
    base.pop_back();
  }
  bool reduced = false;
  if (base == "ax") {
    base = "ah";
    reduced = true;
  }
  for (char& c : base) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
  const bool vowel = phones_detail::in_list(arpabet_vowels(), base);
  if (!phones_detail::in_list(arpabet_phones(), base) || (!vowel && digit >= 0)) {
    throw DataError("flite phone " + quote(flite_phone) + " is not an ARPAbet phone");
  }
  if (!vowel) return base;
  if (stress < -1 || stress > 2) {
    throw DataError("flite phone " + quote(flite_phone) + ": stress " + std::to_string(stress) +
                    " is not 0, 1 or 2");
  }
  const int s = reduced ? 0 : digit >= 0 ? digit : std::max(stress, 0);
  return base + static_cast<char>('0' + s);
}

std::vector<std::string> ipa_to_arpabet(const std::string& ipa, const std::string& where) {
  const std::string label = trim(ipa);
  const std::string low = to_lower(label);
  if (low.empty() || low == "sil" || low == "sp" || low == "<eps>") return {kSilence};
  if (low == "spn") return {kSpokenNoise};
  const auto& table = phones_detail::ipa_table();
  auto it = table.find(label);
  if (it != table.end()) return it->second;
  auto cps = phones_detail::utf8_decode(label);
  cps.erase(std::remove_if(cps.begin(), cps.end(), phones_detail::is_ipa_modifier), cps.end());
  std::string key;
  for (char32_t cp : cps) append_utf8(key, cp);
  it = table.find(key);
  if (it != table.end()) return it->second;
  throw DataError((where.empty() ? std::string() : where + ": ") + "unknown IPA phone " + quote(label) +
                  " (not in " + phones_detail::kIpaTable + ")");
}

// ---------------------------------------------------------------------------------------
// Tokenizer

namespace tokenizer_detail {

const char* table_file(SymbolTable t) {
  return t == SymbolTable::kSpeechBrain ? "phonemenet/text/symbols/speechbrain.txt"
                                        : "phonemenet/text/symbols/espnet.txt";
}

}  // namespace tokenizer_detail

std::string symbol_table_name(SymbolTable table) {
  return table == SymbolTable::kSpeechBrain ? "speechbrain" : "espnet";
}

SymbolTable parse_symbol_table(const std::string& name) {
  const std::string n = to_lower(name);
  if (n == "speechbrain") return SymbolTable::kSpeechBrain;
  if (n == "espnet") return SymbolTable::kEspnet;
  throw ConfigError("unknown symbol table " + quote(name) + "; choices: speechbrain, espnet");
}

Tokenizer::Tokenizer(SymbolTable table) : table_(table), name_(symbol_table_name(table)) {
  const char* file = tokenizer_detail::table_file(table);
  auto lines = split_lines(resource(file));
  for (size_t i = 0; i < lines.size(); ++i) {
    const std::string& s = lines[i];
    if (s.empty() || trim(s) != s) {
      throw FormatError(file, static_cast<int64_t>(i + 1),
                        "expected one symbol without spaces, got " + quote(s));
    }
    symbols_.push_back(s);
    sorted_.emplace_back(s, static_cast<int64_t>(i));
  }
  std::sort(sorted_.begin(), sorted_.end());
  for (size_t i = 1; i < sorted_.size(); ++i) {
    if (sorted_[i].first == sorted_[i - 1].first) {
      throw FormatError(file, sorted_[i].second + 1, "duplicate symbol " + quote(sorted_[i].first));
    }
  }
  auto find = [this, file](const std::string& s) {
    auto it = std::lower_bound(sorted_.begin(), sorted_.end(), std::make_pair(s, int64_t{-1}));
    if (it == sorted_.end() || it->first != s) {
      throw FormatError(file, 0, "symbol table lacks the special symbol " + quote(s));
    }
    return it->second;
  };
  if (table == SymbolTable::kSpeechBrain) {
    pad_id_ = find("@@");
    unk_id_ = find("<unk>");
  } else {
    pad_id_ = find("<blank>");
    unk_id_ = find("<unk>");
    eos_id_ = find("<sos/eos>");
  }
}

std::string Tokenizer::map_phone(const std::string& phone) const {
  if (table_ == SymbolTable::kSpeechBrain) {
    if (is_silence_phone(phone)) return "spn";
    return strip_stress(phone);
  }
  const std::string low = to_lower(trim(phone));
  if (low == "spn") return "<unk>";
  if (is_silence_phone(phone)) return ",";
  return phone;
}

bool Tokenizer::contains(const std::string& phone) const {
  const std::string s = map_phone(phone);
  auto it = std::lower_bound(sorted_.begin(), sorted_.end(), std::make_pair(s, int64_t{-1}));
  return it != sorted_.end() && it->first == s;
}

int64_t Tokenizer::id(const std::string& phone) const {
  const std::string s = map_phone(phone);
  auto it = std::lower_bound(sorted_.begin(), sorted_.end(), std::make_pair(s, int64_t{-1}));
  if (it == sorted_.end() || it->first != s) {
    std::string hint;
    if (table_ == SymbolTable::kEspnet && phones_detail::in_list(arpabet_vowels(), phone)) {
      hint = " (vowels need a stress digit 0/1/2 in this table)";
    }
    throw DataError("phone " + quote(phone) + " has no id in the " + name_ + " symbol table (" +
                    tokenizer_detail::table_file(table_) + ")" + hint);
  }
  return it->second;
}

std::string Tokenizer::symbol(int64_t id) const {
  if (id < 0 || id >= size()) {
    throw DataError("id " + std::to_string(id) + " is outside the " + name_ + " symbol table (" +
                    std::to_string(size()) + " symbols)");
  }
  return symbols_[static_cast<size_t>(id)];
}

std::vector<int64_t> Tokenizer::encode(const std::vector<std::string>& phones) const {
  std::vector<int64_t> ids;
  ids.reserve(phones.size());
  for (const auto& p : phones) ids.push_back(id(p));
  return ids;
}

std::vector<std::string> Tokenizer::decode(const std::vector<int64_t>& ids) const {
  std::vector<std::string> out;
  out.reserve(ids.size());
  for (int64_t i : ids) out.push_back(symbol(i));
  return out;
}

}  // namespace phonemenet
