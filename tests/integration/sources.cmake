list(APPEND PHONEMENET_TEST_SOURCES integration/test_train_stages.cpp integration/test_distributed_cli.cpp
     integration/test_experiment.cpp integration/test_stream.cpp)
