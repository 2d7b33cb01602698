target_sources(phonemenet PRIVATE formats/llf_csv.cpp formats/textgrid.cpp)
