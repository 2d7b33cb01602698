list(APPEND PHONEMENET_TEST_SOURCES unit/modules/test_text_encoder.cpp unit/modules/test_duration_adapter.cpp unit/modules/test_models.cpp
     unit/modules/test_weights.cpp unit/modules/test_model_config.cpp unit/modules/test_wav2vec2.cpp
     unit/modules/test_generate.cpp unit/modules/test_modulation.cpp)
