list(APPEND PHONEMENET_TEST_SOURCES unit/formats/test_llf_csv.cpp unit/formats/test_llf_repairs.cpp
     unit/formats/test_textgrid.cpp)
