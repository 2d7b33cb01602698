#pragma once
/// Phone symbols -> integer ids for a pretrained text encoder's embedding table.
///
/// Two tables ship as embedded data files (one symbol per line, id = 0-based line index):
/// - kSpeechBrain: phonemenet/text/symbols/speechbrain.txt, 42 symbols, SpeechBrain
///   FastSpeech 2 LJSpeech: "@@"=0 (pad), the 39 ARPAbet phones WITHOUT stress in
///   alphabetical order (AA=1 ... ZH=39), "spn"=40, "<unk>"=41.
///   Mapping: stress digits are stripped ("AH0" -> AH=3); every silence ("sil", "spn",
///   "sp", "") becomes "spn" (as SpeechBrain's recipe turns interior silences into spn).
/// - kEspnet: phonemenet/text/symbols/espnet.txt, 78 symbols, ESPnet / HuggingFace
///   FastSpeech2-Conformer (g2p_en_no_space token list): "<blank>"=0 (pad), "<unk>"=1,
///   stressed ARPAbet ("AH0"=2, ...), punctuation , . ' ? ! .., "<sos/eos>"=77.
///   Mapping: vowels must carry a stress digit ("AH" alone is an error: the table has no
///   unstressed-agnostic vowel); silence "sil"/"sp"/"" becomes "," (the table has no
///   silence token; pauses are carried by punctuation) and "spn" becomes "<unk>".
///   The model expects "<sos/eos>" appended at the end; `encode` does NOT append it (so
///   ids stay 1:1 with phones and durations); use `eos_id()`.
/// In both tables a symbol of the table itself (e.g. "," or "<unk>") maps to its own id.
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

namespace phonemenet {

enum class SymbolTable { kSpeechBrain, kEspnet };

/// "speechbrain" / "espnet".
std::string symbol_table_name(SymbolTable table);
/// Inverse of symbol_table_name (case-insensitive); throws ConfigError listing the choices.
SymbolTable parse_symbol_table(const std::string& name);

class Tokenizer {
 public:
  /// Loads the embedded table; throws FormatError (file:line) if the data file is
  /// malformed (empty lines, spaces, duplicate symbols, missing pad/unk/eos).
  explicit Tokenizer(SymbolTable table);

  /// Id of a phone (ARPAbet with or without stress, "sil", "spn", or a table symbol),
  /// after the table's mapping above. Throws DataError naming the phone and the table
  /// when it has no id.
  int64_t id(const std::string& phone) const;
  /// True when `id(phone)` would succeed.
  bool contains(const std::string& phone) const;
  /// The table symbol of an id (symbol(id("AH0")) == "AH" for SpeechBrain, "AH0" for
  /// ESPnet). Throws DataError when out of range.
  std::string symbol(int64_t id) const;
  /// Number of symbols (42 / 78) = rows of the embedding table.
  int64_t size() const { return static_cast<int64_t>(symbols_.size()); }
  /// One id per phone, same length and order.
  std::vector<int64_t> encode(const std::vector<std::string>& phones) const;
  /// Table symbols of ids.
  std::vector<std::string> decode(const std::vector<int64_t>& ids) const;

  int64_t pad_id() const { return pad_id_; }  ///< "@@" = 0 / "<blank>" = 0
  int64_t unk_id() const { return unk_id_; }  ///< "<unk>": 41 / 1
  int64_t eos_id() const { return eos_id_; }  ///< "<sos/eos>" = 77 (ESPnet); -1 for SpeechBrain
  SymbolTable table() const { return table_; }
  const std::string& name() const { return name_; }  ///< "speechbrain" / "espnet"
  const std::vector<std::string>& symbols() const { return symbols_; }

 private:
  std::string map_phone(const std::string& phone) const;

  SymbolTable table_;
  std::string name_;
  std::vector<std::string> symbols_;
  std::vector<std::pair<std::string, int64_t>> sorted_;  // symbol -> id, sorted by symbol
  int64_t pad_id_ = 0, unk_id_ = -1, eos_id_ = -1;
};

}  // namespace phonemenet
