list(APPEND PHONEMENET_TEST_SOURCES
  unit/text/test_text.cpp
  unit/text/test_g2p.cpp
  unit/text/test_align.cpp)
