target_sources(phonemenet PRIVATE modules/text_encoder.cpp modules/duration_adapter.cpp modules/weights.cpp)
