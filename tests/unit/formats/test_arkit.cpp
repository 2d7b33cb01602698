// ARKit name registry: canonical order, tool-specific orders, spelling normalisation.
#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "phonemenet/formats/arkit.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

// scripts/arkit_names.py, the bundled Python scripts' copy, lists the same 52 names in the same order.
TEST(ArkitNames, PythonListMatchesTheLibrary) {
  const std::string path = test::env_or("PHONEMENET_SOURCE_DIR", ".") + "/scripts/arkit_names.py";
  std::ifstream in(path);
  ASSERT_TRUE(in) << path;
  std::stringstream text;
  text << in.rdbuf();
  const std::string s = text.str();
  const size_t list = s.find("ARKIT = [");
  ASSERT_NE(list, std::string::npos) << path;
  const std::string body = s.substr(list, s.find(']', list) - list);
  std::vector<std::string> names;
  const std::regex quoted("\"([A-Za-z]+)\"");
  for (auto it = std::sregex_iterator(body.begin(), body.end(), quoted); it != std::sregex_iterator(); ++it)
    names.push_back((*it)[1]);
  EXPECT_EQ(names, arkit_names());
}

TEST(Arkit, OrdersAndNames) {
  ASSERT_EQ(arkit_names().size(), 52u);
  EXPECT_EQ(arkit_names()[17], "jawOpen");
  EXPECT_EQ(arkit_names()[51], "tongueOut");
  const auto& llf = arkit_llf_csv_order();
  ASSERT_EQ(llf.size(), 52u);
  EXPECT_EQ(llf[15], "JawRight");
  EXPECT_EQ(llf[16], "JawLeft");
  EXPECT_EQ(llf[21], "MouthRight");
  EXPECT_EQ(arkit_beat_order().size(), 51u);
  EXPECT_EQ(arkit_alphabetical_order().front(), "browDownLeft");
  EXPECT_EQ(arkit_mediapipe_order().front(), "_neutral");
  EXPECT_EQ(arkit_index("EyeBlinkLeft"), 0);
  EXPECT_EQ(arkit_index("eyeBlink_L"), 0);
  EXPECT_EQ(arkit_index("MOUTHSMILE_R"), 24);
  EXPECT_EQ(arkit_index("nonsense"), -1);
  EXPECT_EQ(arkit_underscore_name(0), "eyeBlink_L");
  EXPECT_EQ(arkit_pascal_name(17), "JawOpen");
  for (int i = 0; i < kArkitCount; ++i) {
    EXPECT_EQ(arkit_index(arkit_pascal_name(i)), i);
    EXPECT_EQ(arkit_index(arkit_underscore_name(i)), i);
  }
  EXPECT_THROW(arkit_indices({"jawOpen", "JawOpen"}), std::invalid_argument);
}

}  // namespace
}  // namespace phonemenet
