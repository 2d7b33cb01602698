// Text normalisation, flite G2P and durations, cumulative frame rounding.
#include "phonemenet/text/g2p.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <map>
#include <utility>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/core/timing.h"
#include "phonemenet/text/flite_internal.h"
#include "phonemenet/text/phones.h"

extern "C" {
cst_voice* register_cmu_us_kal(const char* voxdir);
cst_voice* register_cmu_us_kal16(const char* voxdir);
cst_voice* register_cmu_us_awb(const char* voxdir);
cst_voice* register_cmu_us_rms(const char* voxdir);
cst_voice* register_cmu_us_slt(const char* voxdir);
void usenglish_init(cst_voice* v);
cst_lexicon* cmulex_init(void);
}

namespace phonemenet {

// ---------------------------------------------------------------------------------------
// flite voice, lock and forced utterances

namespace flite_detail {

std::mutex& flite_mutex() {
  static std::mutex m;
  return m;
}

cst_voice* voice() {
  static cst_voice* v = [] {
    flite_init();
    flite_add_lang("eng", usenglish_init, cmulex_init);
    flite_add_lang("usenglish", usenglish_init, cmulex_init);
    cst_voice* kal = register_cmu_us_kal(nullptr);
    if (kal == nullptr) throw DataError("flite: could not register the cmu_us_kal voice");
    return kal;
  }();
  return v;
}

cst_voice* named_voice(const std::string& name) {
  using Register = cst_voice* (*)(const char*);
  static const std::vector<std::pair<std::string, Register>> kVoices = {{"kal16", register_cmu_us_kal16},
                                                                        {"awb", register_cmu_us_awb},
                                                                        {"rms", register_cmu_us_rms},
                                                                        {"slt", register_cmu_us_slt}};
  if (name == "kal") return voice();
  static std::map<std::string, cst_voice*> registered;
  auto it = registered.find(name);
  if (it != registered.end()) return it->second;
  for (const auto& [known, reg] : kVoices) {
    if (known != name) continue;
    voice();  // flite_init and the languages
    cst_voice* v = reg(nullptr);
    if (v == nullptr) throw DataError("flite: could not register the cmu_us_" + name + " voice");
    registered[name] = v;
    return v;
  }
  throw ConfigError("unknown flite voice " + quote(name) + " (known: kal, kal16, awb, rms, slt)");
}

std::string arpabet_to_flite(const std::string& phone) {
  if (is_silence_phone(phone)) return "pau";
  if (!is_arpabet(phone)) throw DataError(quote(phone) + " is not an ARPAbet phone");
  std::string base = strip_stress(phone);
  const int stress = stress_of(phone);
  base = to_lower(base);
  if (!is_vowel(phone)) return base;
  if (base == "ah" && stress <= 0) return "ax0";
  return base + (stress > 0 ? "1" : "0");
}

UttPtr build_forced_utterance(const std::vector<ForcedPiece>& pieces) {
  // Validate (and convert) before touching flite: flite aborts on unknown phones.
  std::vector<std::vector<std::string>> converted;
  for (const auto& piece : pieces) {
    std::vector<std::string> fl;
    for (const auto& p : piece.phones) {
      if (is_silence_phone(p)) {
        throw DataError("word " + quote(piece.word) + ": silence " + quote(p) +
                        " inside a word; give it as its own pause piece");
      }
      fl.push_back(arpabet_to_flite(p));
    }
    converted.push_back(std::move(fl));
  }
  UttPtr u(new_utterance());
  utt_init(u.get(), voice());
  cst_relation* tokens = utt_relation_create(u.get(), "Token");
  cst_relation* words = utt_relation_create(u.get(), "Word");
  for (size_t i = 0; i < pieces.size(); ++i) {
    if (converted[i].empty()) continue;
    const std::string name = pieces[i].word.empty() ? "word" : pieces[i].word;
    cst_item* t = relation_append(tokens, nullptr);
    item_set_string(t, "name", name.c_str());
    item_set_string(t, "whitespace", " ");
    item_set_string(t, "prepunctuation", "");
    item_set_string(t, "punc", "");
    cst_val* list = nullptr;
    for (auto it = converted[i].rbegin(); it != converted[i].rend(); ++it) {
      list = cons_val(string_val(it->c_str()), list);
    }
    item_set(t, "phones", list);
    cst_item* w = item_add_daughter(t, nullptr);
    item_set_string(w, "name", name.c_str());
    relation_append(words, w);
  }
  static const cst_synth_module kSteps[] = {{"pos_tagger_func", default_pos_tagger},
                                            {"phrasing_func", default_phrasing},
                                            {"lexical_insertion_func", default_lexical_insertion},
                                            {nullptr, nullptr}};
  if (apply_synth_method(u.get(), kSteps) == nullptr) {
    throw DataError("flite: lexical insertion failed");
  }
  cst_relation* segs = utt_relation(u.get(), "Segment");
  // Insert the pauses at their places.
  cst_item* s = relation_head(segs);
  for (size_t i = 0; i < pieces.size(); ++i) {
    if (converted[i].empty()) {
      cst_item* pau = s ? item_prepend(s, nullptr) : relation_append(segs, nullptr);
      item_set_string(pau, "name", "pau");
      continue;
    }
    for (size_t k = 0; k < converted[i].size(); ++k) {
      if (s == nullptr) throw DataError("flite: fewer segments than given phones");
      s = item_next(s);
    }
  }
  if (s != nullptr) throw DataError("flite: more segments than given phones");
  static const cst_synth_module kIntonation[] = {{"intonation_func", cart_intonation}, {nullptr, nullptr}};
  if (apply_synth_method(u.get(), kIntonation) == nullptr) {
    throw DataError("flite: intonation failed");
  }
  return u;
}

std::vector<double> segment_durations(cst_utterance* u, double stretch) {
  feat_set_float(u->features, "duration_stretch", static_cast<float>(stretch));
  static const cst_synth_module kDuration[] = {{"duration_model_func", cart_duration}, {nullptr, nullptr}};
  if (apply_synth_method(u, kDuration) == nullptr) throw DataError("flite: duration model failed");
  std::vector<double> out;
  double prev = 0;
  for (cst_item* s = relation_head(utt_relation(u, "Segment")); s; s = item_next(s)) {
    const double end = item_feat_float(s, "end");
    out.push_back(std::max(0.0, end - prev));  // the CART cannot go below 0 in practice
    prev = std::max(prev, end);
  }
  return out;
}

}  // namespace flite_detail

// ---------------------------------------------------------------------------------------
// Text normalisation: UTF-8 -> ASCII flite input, with errors naming the character.

namespace g2p_detail {

std::string hex_code(char32_t cp) {
  static const char* digits = "0123456789ABCDEF";
  std::string h;
  for (char32_t v = cp; v > 0 || h.size() < 4; v >>= 4) h.insert(h.begin(), digits[v & 0xF]);
  return "U+" + h;
}

// ASCII for one Latin-1 / Latin Extended-A letter; false when `cp` is not one.
bool fold_latin(char32_t cp, std::string& out) {
  // U+00C0..U+00FF; placeholders: '1' AE, '2' ae, '3' Th, '4' th, '5' ss, '*' not a letter.
  static const char kLatin1[] = "AAAAAA1CEEEEIIIIDNOOOOO*OUUUUY35aaaaaa2ceeeeiiiidnooooo*ouuuuy4y";
  // U+0100..U+017F; '6' IJ, '7' ij, '8' OE, '9' oe.
  static const char kExtA[] =
      "AaAaAaCcCcCcCcDdDdEeEeEeEeEeGgGgGgGgHhHhIiIiIiIiIi67JjKkkLlLlLlLlLlNnNnNnnNnOoOoOo89RrRrRrSs"
      "SsSsSsTtTtTtUuUuUuUuUuUuWwYyYZzZzZzs";
  static_assert(sizeof(kLatin1) == 65 && sizeof(kExtA) == 129, "fold tables cover 64 + 128 letters");
  char c = 0;
  if (cp >= 0xC0 && cp <= 0xFF) c = kLatin1[cp - 0xC0];
  if (cp >= 0x100 && cp <= 0x17F) c = kExtA[cp - 0x100];
  static const char* const kMulti[] = {"AE", "ae", "Th", "th", "ss", "IJ", "ij", "OE", "oe"};
  if (c == 0 || c == '*') return false;
  if (c >= '1' && c <= '9') {
    out += kMulti[c - '1'];
  } else {
    out += c;
  }
  return true;
}

// One non-ASCII code point -> ASCII replacement; false when unsupported.
bool map_unicode(char32_t cp, std::string& out) {
  if (fold_latin(cp, out)) return true;
  if (cp >= 0x0300 && cp <= 0x036F) return true;  // combining accents (decomposed text): drop
  switch (cp) {
    case 0x00A0:
    case 0x1680:
    case 0x202F:
    case 0x205F:
    case 0x3000:
    case 0x2028:
    case 0x2029:
      out += ' ';
      return true;
    case 0x200B:
    case 0x200C:
    case 0x200D:
    case 0x2060:
    case 0xFEFF:
    case 0x00AD:
      return true;  // zero-width characters, soft hyphen
    case 0x2018:
    case 0x2019:
    case 0x201A:
    case 0x201B:
    case 0x2032:
    case 0x02BC:
    case 0x00B4:
      out += '\'';
      return true;
    case 0x201C:
    case 0x201D:
    case 0x201E:
    case 0x201F:
    case 0x2033:
    case 0x00AB:
    case 0x00BB:
    case 0x2039:
    case 0x203A:
      out += '"';
      return true;
    case 0x2010:
    case 0x2011:
    case 0x2012:
    case 0x2212:
      out += '-';
      return true;
    case 0x2013:
    case 0x2014:
    case 0x2015:
      out += " , ";  // en / em dash: a pause
      return true;
    case 0x2026:
      out += "...";
      return true;
    case 0x00A1:
    case 0x00BF:
    case 0x00B7:
    case 0x2022:
      out += ' ';
      return true;
    case 0x00D7:
      out += " times ";
      return true;
    case 0x00B0:
      out += " degrees ";
      return true;
    default:
      break;
  }
  if (cp >= 0x2000 && cp <= 0x200A) {  // typographic spaces
    out += ' ';
    return true;
  }
  return false;
}

std::string describe_char(char32_t cp) {
  std::string shown = cp < 0x20 || cp == 0x7F || (cp >= 0x80 && cp < 0xA0) ? std::string() : [&] {
    std::string e;
    append_utf8(e, cp);
    return e;
  }();
  return (shown.empty() ? std::string("control character ") : quote(shown) + " ") + "(" + hex_code(cp) + ")";
}

// UTF-8 -> ASCII text for flite. Throws DataError naming the first unsupported character and
// its 0-based code-point position.
std::string normalise_text(const std::string& text) {
  std::string out;
  size_t position = 0;
  for (size_t i = 0; i < text.size(); ++position) {
    const auto c = static_cast<unsigned char>(text[i]);
    const int n = c < 0x80 ? 1 : (c >> 5) == 6 ? 2 : (c >> 4) == 14 ? 3 : (c >> 3) == 30 ? 4 : 0;
    bool ok = n > 0 && i + n <= text.size();
    char32_t cp = n == 1 ? c : n == 2 ? (c & 0x1F) : n == 3 ? (c & 0x0F) : (c & 0x07);
    for (int k = 1; ok && k < n; ++k) {
      const auto cc = static_cast<unsigned char>(text[i + k]);
      ok = (cc & 0xC0) == 0x80;
      cp = (cp << 6) | (cc & 0x3F);
    }
    if (!ok) {
      throw DataError("text " + quote(text) + ": invalid UTF-8 at byte " + std::to_string(i));
    }
    i += n;
    if (cp == '\t' || cp == '\n' || cp == '\r') {
      out += ' ';
    } else if (cp == '&') {
      out += " and ";  // flite would say "ampersand"
    } else if (cp >= 0x20 && cp < 0x7F) {
      out += static_cast<char>(cp);
    } else if (!map_unicode(cp, out)) {
      throw DataError("text " + quote(text) + ": unsupported " + describe_char(cp) + " at position " +
                      std::to_string(position) + " (English text in Latin script only)");
    }
  }
  return out;
}

bool has_alnum(const std::string& s) {
  for (char c : s) {
    if (std::isalnum(static_cast<unsigned char>(c))) return true;
  }
  return false;
}

// text_to_phones's flite steps: text analysis up to (not including) durations.
const cst_synth_module kTextSteps[] = {{"tokenizer_func", default_tokenization},
                                       {"textanalysis_func", default_textanalysis},
                                       {"pos_tagger_func", default_pos_tagger},
                                       {"phrasing_func", default_phrasing},
                                       {"lexical_insertion_func", default_lexical_insertion},
                                       {"pause_insertion_func", default_pause_insertion},
                                       {"intonation_func", cart_intonation},
                                       {"postlex_func", nullptr},
                                       {nullptr, nullptr}};

struct RawPhone {
  std::string phone;
  double seconds = 0;
  int word = -1;  // index into the flite Word list
};

struct RawWord {
  std::string text, token;
};

void check_options(const G2pOptions& o) {
  if (!(o.speaking_rate > 0) || !std::isfinite(o.speaking_rate)) {
    throw ConfigError("g2p: speaking_rate must be a positive number, got " + std::to_string(o.speaking_rate));
  }
  if (o.fps <= 0) throw ConfigError("g2p: fps must be positive, got " + std::to_string(o.fps));
}

}  // namespace g2p_detail

namespace flite_detail {

std::string flite_text(const std::string& text) {
  const std::string ascii = g2p_detail::normalise_text(text);
  if (ascii.find_first_not_of(' ') == std::string::npos) {
    throw DataError("text " + quote(text) + " is empty");
  }
  if (!g2p_detail::has_alnum(ascii)) {
    throw DataError("text " + quote(text) + " has no pronounceable word");
  }
  return ascii;
}

G2pResult utterance_timing(cst_utterance* u, const std::vector<double>& seconds, const G2pOptions& options,
                           const std::string& text) {
  size_t segments = 0;
  for (cst_item* s = relation_head(utt_relation(u, "Segment")); s; s = item_next(s)) ++segments;
  if (seconds.size() != segments) {
    throw DataError("text " + quote(text) + ": flite gave " + std::to_string(seconds.size()) +
                    " durations for a different number of segments");
  }
  std::vector<g2p_detail::RawPhone> raw;
  std::vector<g2p_detail::RawWord> raw_words;
  {
    std::map<const cst_item*, int> word_index;
    for (cst_item* w = relation_head(utt_relation(u, "Word")); w; w = item_next(w)) {
      word_index[w] = static_cast<int>(raw_words.size());
      std::string name = item_feat_string(w, "name");
      if (name.size() > 1 && name[0] == '_') name.erase(0, 1);  // flite's letter names ("_a")
      raw_words.push_back({name, ffeature_string(w, "R:Token.parent.name")});
    }
    size_t k = 0;
    for (cst_item* s = relation_head(utt_relation(u, "Segment")); s; s = item_next(s), ++k) {
      g2p_detail::RawPhone p;
      const std::string name = item_feat_string(s, "name");
      p.seconds = seconds.at(k);
      if (name == "pau") {
        p.phone = kSilence;
      } else {
        const cst_item* w = path_to_item(s, "R:SylStructure.parent.parent.R:Word");
        auto it = w ? word_index.find(w) : word_index.end();
        // Segments added after lexical insertion (post-lexical rules) belong to the previous word.
        p.word = it != word_index.end() ? it->second : (raw.empty() ? -1 : raw.back().word);
        const char* stress = ffeature_string(s, "R:SylStructure.parent.stress");
        p.phone = flite_to_arpabet(name, std::string(stress) == "1" ? 1 : 0);
        if (p.word < 0) {
          throw DataError("text " + quote(text) + ": flite segment " + quote(name) + " belongs to no word");
        }
      }
      raw.push_back(std::move(p));
    }
  }

  // Select phones per options, then time them from 0.
  std::vector<size_t> keep;
  for (size_t i = 0; i < raw.size(); ++i) {
    if (raw[i].phone == kSilence) {
      const bool edge = i == 0 || i + 1 == raw.size();
      if (edge ? !options.edge_silences : !options.pauses_at_punctuation) continue;
      if (!keep.empty() && raw[keep.back()].phone == kSilence) {  // merge adjacent pauses
        raw[keep.back()].seconds += raw[i].seconds;
        continue;
      }
    }
    keep.push_back(i);
  }
  G2pResult result;
  result.fps = options.fps;
  std::map<int, int> out_word;  // flite word index -> result word index
  std::vector<double> kept_seconds;
  double t = 0;
  for (size_t i : keep) {
    const auto& r = raw[i];
    G2pPhone p;
    p.phone = r.phone;
    p.start = t;
    t += r.seconds;
    p.end = t;
    if (r.word >= 0) {
      auto it = out_word.find(r.word);
      if (it == out_word.end()) {
        G2pWord w;
        w.text = raw_words[static_cast<size_t>(r.word)].text;
        w.token = raw_words[static_cast<size_t>(r.word)].token;
        w.start = p.start;
        w.first_phone = static_cast<int>(result.phones.size());
        it = out_word.emplace(r.word, static_cast<int>(result.words.size())).first;
        result.words.push_back(std::move(w));
      }
      p.word = it->second;
      G2pWord& w = result.words[static_cast<size_t>(p.word)];
      w.end = p.end;
      w.num_phones = static_cast<int>(result.phones.size()) + 1 - w.first_phone;
    }
    kept_seconds.push_back(r.seconds);
    result.phones.push_back(std::move(p));
  }
  if (result.words.empty()) {
    throw DataError("text " + quote(text) + " has no pronounceable word");
  }
  result.total_seconds = t;
  result.frames = durations_to_frames(kept_seconds, options.fps);
  return result;
}

}  // namespace flite_detail

// ---------------------------------------------------------------------------------------
// Public API

std::vector<std::string> G2pResult::phone_symbols() const {
  std::vector<std::string> out;
  out.reserve(phones.size());
  for (const auto& p : phones) out.push_back(p.phone);
  return out;
}

std::vector<int64_t> durations_to_frames(const std::vector<double>& seconds, int fps) {
  if (fps <= 0) throw ConfigError("durations_to_frames: fps must be positive, got " + std::to_string(fps));
  return round_cumulative(seconds, fps, "durations_to_frames");
}

TextGrid timing_textgrid(const G2pResult& timing) {
  TextGrid tg;
  tg.xmin = 0;
  tg.xmax = timing.total_seconds;
  TextGridTier words{"words", true, 0, timing.total_seconds, {}, {}};
  double at = 0;
  for (const G2pWord& w : timing.words) {
    if (w.end <= w.start) continue;
    if (w.start > at + 1e-9) words.intervals.push_back({at, w.start, ""});
    words.intervals.push_back({std::max(at, w.start), w.end, w.text});
    at = w.end;
  }
  if (at < timing.total_seconds - 1e-9 || words.intervals.empty()) {
    words.intervals.push_back({at, timing.total_seconds, ""});
  }
  TextGridTier phones{"phones", true, 0, timing.total_seconds, {}, {}};
  for (const G2pPhone& p : timing.phones) {
    if (p.end <= p.start) continue;
    phones.intervals.push_back({p.start, p.end, is_silence_label(p.phone) ? "" : p.phone});
  }
  if (phones.intervals.empty()) phones.intervals.push_back({0, timing.total_seconds, ""});
  phones.intervals.back().xmax = timing.total_seconds;
  tg.tiers = {words, phones};
  return tg;
}

G2pResult text_to_phones(const std::string& text, const G2pOptions& options) {
  g2p_detail::check_options(options);
  const std::string ascii = flite_detail::flite_text(text);

  std::lock_guard<std::mutex> lock(flite_detail::flite_mutex());
  flite_detail::UttPtr u(new_utterance());
  utt_set_input_text(u.get(), ascii.c_str());
  utt_init(u.get(), flite_detail::voice());
  if (apply_synth_method(u.get(), g2p_detail::kTextSteps) == nullptr) {
    throw DataError("text " + quote(text) + ": flite text analysis failed");
  }
  const auto durations = flite_detail::segment_durations(u.get(), 1.0 / options.speaking_rate);
  return flite_detail::utterance_timing(u.get(), durations, options, text);
}

std::vector<std::string> word_to_phones(const std::string& word) {
  if (word.empty()) throw DataError("word_to_phones: empty word");
  std::string low;
  for (char c : word) {
    const auto u = static_cast<unsigned char>(c);
    if (!std::isalpha(u) && c != '\'' && c != '-') {
      throw DataError("word_to_phones: word " + quote(word) +
                      " may only contain ASCII letters, apostrophes and hyphens");
    }
    low += static_cast<char>(std::tolower(u));
  }
  std::vector<std::string> parts;  // hyphenated words: each part on its own
  std::string cur;
  for (char c : low + "-") {
    if (c == '-') {
      if (!g2p_detail::has_alnum(cur)) cur.clear();
      if (!cur.empty()) parts.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  if (parts.empty()) throw DataError("word_to_phones: word " + quote(word) + " has no letters");
  std::vector<std::string> out;
  std::lock_guard<std::mutex> lock(flite_detail::flite_mutex());
  cst_lexicon* lex = val_lexicon(feat_val(flite_detail::voice()->features, "lexicon"));
  for (const auto& part : parts) {
    cst_val* phones = lex_lookup(lex, part.c_str(), nullptr, nullptr);
    for (const cst_val* p = phones; p; p = val_cdr(p)) {
      out.push_back(flite_to_arpabet(val_string(val_car(p))));
    }
    delete_val(phones);
  }
  if (out.empty()) throw DataError("word_to_phones: no pronunciation for " + quote(word));
  return out;
}

std::vector<double> relative_phone_durations(const std::vector<std::string>& phones) {
  std::vector<flite_detail::ForcedPiece> pieces;
  for (const auto& p : phones) {
    if (!is_arpabet(p) && !is_silence_phone(p)) {
      throw DataError("relative_phone_durations: " + quote(p) + " is not an ARPAbet phone");
    }
    if (is_silence_phone(p)) {
      pieces.push_back({"", {}});
    } else {
      if (pieces.empty() || pieces.back().phones.empty()) pieces.push_back({"word", {}});
      pieces.back().phones.push_back(p);
    }
  }
  if (pieces.empty()) return {};
  std::lock_guard<std::mutex> lock(flite_detail::flite_mutex());
  auto u = flite_detail::build_forced_utterance(pieces);
  return flite_detail::segment_durations(u.get(), 1.0);
}

}  // namespace phonemenet
