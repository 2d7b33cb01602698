target_sources(phonemenet PRIVATE formats/llf_csv.cpp formats/beat_json.cpp formats/textgrid.cpp)
