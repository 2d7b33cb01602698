# Audio-driven baselines (issue 15): speech input, log-mel front end, FaceFormer, CodeTalker stage 2,
# chunk audio, training, loading runs, configs.
list(APPEND PHONEMENET_TEST_SOURCES unit/baselines/test_audio_input.cpp unit/baselines/test_models.cpp
     unit/baselines/test_train.cpp)
list(APPEND PHONEMENET_TEST_SOURCES unit/baselines/test_vocaset.cpp)
