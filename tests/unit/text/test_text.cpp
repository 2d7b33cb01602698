// Phone inventory, flite / IPA mapping and symbol-table tokenizers.
#include <set>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/resources.h"
#include "phonemenet/text/phones.h"
#include "phonemenet/text/tokenizer.h"
#include "tests/support.h"

namespace phonemenet {

TEST(Phones, InventoryHas39PhonesAnd15Vowels) {
  const auto& phones = arpabet_phones();
  EXPECT_EQ(phones.size(), 39u);
  EXPECT_EQ(std::set<std::string>(phones.begin(), phones.end()).size(), 39u);
  EXPECT_TRUE(std::is_sorted(phones.begin(), phones.end()));
  EXPECT_EQ(arpabet_vowels().size(), 15u);
  for (const auto& v : arpabet_vowels()) {
    EXPECT_NE(std::find(phones.begin(), phones.end(), v), phones.end()) << v;
  }
}

TEST(Phones, StressHelpers) {
  EXPECT_EQ(strip_stress("AH0"), "AH");
  EXPECT_EQ(strip_stress("ER2"), "ER");
  EXPECT_EQ(strip_stress("T"), "T");
  EXPECT_EQ(strip_stress("sil"), "sil");
  EXPECT_EQ(stress_of("IY1"), 1);
  EXPECT_EQ(stress_of("IY"), -1);
  EXPECT_EQ(stress_of("K"), -1);
  EXPECT_EQ(with_stress("AE", 2), "AE2");
  PN_EXPECT_THROW_WITH(with_stress("K", 1), DataError, "'K'");
  PN_EXPECT_THROW_WITH(with_stress("AE", 3), DataError, "stress 3");
  EXPECT_TRUE(is_vowel("AH0"));
  EXPECT_TRUE(is_vowel("OY"));
  EXPECT_FALSE(is_vowel("NG"));
  EXPECT_FALSE(is_vowel("sil"));
  EXPECT_TRUE(is_silence_phone("sil"));
  EXPECT_TRUE(is_silence_phone(""));
  EXPECT_TRUE(is_silence_phone("SP"));
  EXPECT_TRUE(is_silence_phone("spn"));
  EXPECT_FALSE(is_silence_phone("S"));
  EXPECT_TRUE(is_arpabet("AA1"));
  EXPECT_TRUE(is_arpabet("AA"));
  EXPECT_TRUE(is_arpabet("sil"));
  EXPECT_FALSE(is_arpabet("T1"));
  EXPECT_FALSE(is_arpabet("AA3"));
  EXPECT_FALSE(is_arpabet("ax"));
  EXPECT_FALSE(is_arpabet("aa1"));
}

TEST(Phones, FliteToArpabet) {
  EXPECT_EQ(flite_to_arpabet("ax"), "AH0");
  EXPECT_EQ(flite_to_arpabet("ax0"), "AH0");
  EXPECT_EQ(flite_to_arpabet("ax", 1), "AH0");  // ax is always the reduced vowel
  EXPECT_EQ(flite_to_arpabet("ah", 1), "AH1");
  EXPECT_EQ(flite_to_arpabet("ae1"), "AE1");
  EXPECT_EQ(flite_to_arpabet("er0"), "ER0");
  EXPECT_EQ(flite_to_arpabet("iy"), "IY0");
  EXPECT_EQ(flite_to_arpabet("t"), "T");
  EXPECT_EQ(flite_to_arpabet("hh"), "HH");
  EXPECT_EQ(flite_to_arpabet("pau"), kSilence);
  PN_EXPECT_THROW_WITH(flite_to_arpabet("qq"), DataError, "'qq'");
  PN_EXPECT_THROW_WITH(flite_to_arpabet("t1"), DataError, "'t1'");
  // Every inventory phone round-trips through its lower-case flite name.
  for (const auto& p : arpabet_phones()) {
    std::string low = p;
    for (char& c : low) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    EXPECT_EQ(flite_to_arpabet(low, 1), is_vowel(p) ? p + "1" : p);
  }
}

TEST(Phones, IpaTableMapsMfaPhones) {
  using V = std::vector<std::string>;
  EXPECT_EQ(ipa_to_arpabet("ɑ"), V{"AA1"});
  EXPECT_EQ(ipa_to_arpabet("ɑː"), V{"AA1"});
  EXPECT_EQ(ipa_to_arpabet("tʲ"), V{"T"});  // palatalised: stripped, then T
  EXPECT_EQ(ipa_to_arpabet("kʰ"), V{"K"});  // aspirated
  EXPECT_EQ(ipa_to_arpabet("ɡʷ"), V{"G"});  // labialised
  EXPECT_EQ(ipa_to_arpabet("ɹ"), V{"R"});
  EXPECT_EQ(ipa_to_arpabet("aj"), V{"AY1"});
  EXPECT_EQ(ipa_to_arpabet("ɚ"), V{"ER0"});
  EXPECT_EQ(ipa_to_arpabet("ə"), V{"AH0"});
  EXPECT_EQ(ipa_to_arpabet("ʔ"), V{"T"});
  EXPECT_EQ(ipa_to_arpabet("ɾ"), V{"T"});
  EXPECT_EQ(ipa_to_arpabet("n̩"), (V{"AH0", "N"}));
  EXPECT_EQ(ipa_to_arpabet("dʒ"), V{"JH"});
  EXPECT_EQ(ipa_to_arpabet("t͡ʃ"), V{"CH"});
  EXPECT_EQ(ipa_to_arpabet(""), V{kSilence});
  EXPECT_EQ(ipa_to_arpabet("sil"), V{kSilence});
  EXPECT_EQ(ipa_to_arpabet("spn"), V{kSpokenNoise});
  // Everything the table produces is valid ARPAbet.
  for (const char* ipa : {"i",  "ɪ",  "e",  "ɛ",  "æ", "a", "ɒ", "ɔ", "o", "ʊ", "u", "ʉ", "ʌ", "ɝ",
                          "ej", "ow", "aw", "ɔj", "ŋ", "θ", "ð", "ʃ", "ʒ", "ɫ", "ç", "ɟ", "c"}) {
    for (const auto& a : ipa_to_arpabet(ipa)) EXPECT_TRUE(is_arpabet(a)) << ipa << " -> " << a;
  }
}

TEST(Phones, UnknownIpaPhoneIsAnErrorNamingIt) {
  PN_EXPECT_THROW_WITH(ipa_to_arpabet("ʙ", "take.TextGrid:42"), DataError,
                       "take.TextGrid:42: unknown IPA phone 'ʙ'");
  PN_EXPECT_THROW_WITH(ipa_to_arpabet("XYZ"), DataError, "ipa_to_arpabet.tsv");
}

TEST(Phones, IpaTableIsEmbedded) {
  EXPECT_TRUE(has_resource("phonemenet/text/symbols/ipa_to_arpabet.tsv"));
  EXPECT_TRUE(has_resource("phonemenet/text/symbols/speechbrain.txt"));
  EXPECT_TRUE(has_resource("phonemenet/text/symbols/espnet.txt"));
}

// --- Tokenizer

TEST(Tokenizer, SpeechBrainTableLayout) {
  Tokenizer tok(SymbolTable::kSpeechBrain);
  EXPECT_EQ(tok.size(), 42);
  EXPECT_EQ(tok.name(), "speechbrain");
  EXPECT_EQ(tok.pad_id(), 0);
  EXPECT_EQ(tok.symbol(0), "@@");
  EXPECT_EQ(tok.id("AA"), 1);
  EXPECT_EQ(tok.id("AH0"), 3);  // stress stripped
  EXPECT_EQ(tok.id("AH1"), 3);
  EXPECT_EQ(tok.id("ZH"), 39);
  EXPECT_EQ(tok.id("spn"), 40);
  EXPECT_EQ(tok.id(kSilence), 40);  // every silence is spn
  EXPECT_EQ(tok.unk_id(), 41);
  EXPECT_EQ(tok.eos_id(), -1);
  // The 39 phones sit at 1..39 in inventory order.
  for (size_t i = 0; i < arpabet_phones().size(); ++i) {
    EXPECT_EQ(tok.id(arpabet_phones()[i]), static_cast<int64_t>(i + 1));
  }
}

TEST(Tokenizer, EspnetTableLayout) {
  Tokenizer tok(SymbolTable::kEspnet);
  EXPECT_EQ(tok.size(), 78);
  EXPECT_EQ(tok.pad_id(), 0);
  EXPECT_EQ(tok.symbol(0), "<blank>");
  EXPECT_EQ(tok.unk_id(), 1);
  EXPECT_EQ(tok.id("AH0"), 2);
  EXPECT_EQ(tok.id("N"), 3);
  EXPECT_EQ(tok.id(","), 23);
  EXPECT_EQ(tok.id(kSilence), 23);     // silence -> ","
  EXPECT_EQ(tok.id(kSpokenNoise), 1);  // spn -> <unk>
  EXPECT_EQ(tok.id("OY0"), 75);
  EXPECT_EQ(tok.eos_id(), 77);
  EXPECT_EQ(tok.symbol(77), "<sos/eos>");
  // All 15 vowels x 3 stresses and the 24 consonants are present.
  for (const auto& p : arpabet_phones()) {
    if (is_vowel(p)) {
      for (int s = 0; s <= 2; ++s) EXPECT_TRUE(tok.contains(with_stress(p, s))) << p << s;
    } else {
      EXPECT_TRUE(tok.contains(p)) << p;
    }
  }
}

TEST(Tokenizer, RoundTripsBothTables) {
  const std::vector<std::string> phones = {"sil", "HH", "AH0", "L", "OW1", "W", "ER1", "L", "D", "sil"};
  Tokenizer sb(SymbolTable::kSpeechBrain);
  const auto sb_ids = sb.encode(phones);
  ASSERT_EQ(sb_ids.size(), phones.size());
  EXPECT_EQ(sb.decode(sb_ids),
            (std::vector<std::string>{"spn", "HH", "AH", "L", "OW", "W", "ER", "L", "D", "spn"}));
  EXPECT_EQ(sb.encode(sb.decode(sb_ids)), sb_ids);

  Tokenizer es(SymbolTable::kEspnet);
  const auto es_ids = es.encode(phones);
  EXPECT_EQ(es.decode(es_ids),
            (std::vector<std::string>{",", "HH", "AH0", "L", "OW1", "W", "ER1", "L", "D", ","}));
  EXPECT_EQ(es.encode(es.decode(es_ids)), es_ids);
  // Every symbol of both tables round-trips id -> symbol -> id.
  for (const Tokenizer* t : {&sb, &es}) {
    for (int64_t i = 0; i < t->size(); ++i) EXPECT_EQ(t->id(t->symbol(i)), i) << t->name();
  }
}

TEST(Tokenizer, MissingSymbolNamesPhoneAndTable) {
  Tokenizer sb(SymbolTable::kSpeechBrain);
  PN_EXPECT_THROW_WITH(sb.id("QQ"), DataError, "'QQ' has no id in the speechbrain symbol table");
  PN_EXPECT_THROW_WITH(sb.id(","), DataError, "speechbrain");
  PN_EXPECT_THROW_WITH(sb.symbol(42), DataError, "id 42");
  Tokenizer es(SymbolTable::kEspnet);
  PN_EXPECT_THROW_WITH(es.id("AH"), DataError, "stress digit");
  PN_EXPECT_THROW_WITH(es.encode({"K", "AE1", "XX"}), DataError, "'XX' has no id in the espnet");
  PN_EXPECT_THROW_WITH(es.symbol(-1), DataError, "id -1");
  EXPECT_FALSE(es.contains("AH"));
  EXPECT_TRUE(es.contains("AH2"));
}

TEST(Tokenizer, ParsesTableNames) {
  EXPECT_EQ(parse_symbol_table("SpeechBrain"), SymbolTable::kSpeechBrain);
  EXPECT_EQ(parse_symbol_table("espnet"), SymbolTable::kEspnet);
  EXPECT_EQ(symbol_table_name(SymbolTable::kEspnet), "espnet");
  PN_EXPECT_THROW_WITH(parse_symbol_table("ming024"), ConfigError, "'ming024'");
}

}  // namespace phonemenet
