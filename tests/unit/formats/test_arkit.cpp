// ARKit name registry: canonical order, tool-specific orders, spelling normalisation.
#include <gtest/gtest.h>

#include <stdexcept>

#include "phonemenet/formats/arkit.h"

namespace phonemenet {
namespace {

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
